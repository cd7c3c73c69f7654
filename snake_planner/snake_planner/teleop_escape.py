"""
A way out of the clearance margin for teleoperation (no rclpy).

An obstacle set can arrive, or change, while the links are already inside its margin: the
obstacle node started after the motion, or an update put an obstacle onto the arm. No
candidate keeps the margin then, and the goal could never be reached. The teleop cycle keeps
a floor instead for the obstacles the links were found inside the margin of: the clearance
they had then, less FLOOR_DIP (teleop_checks.Checker.set_floor), so they go no deeper, and
the margin from every other obstacle (`obstacles_outside`). `escape_path` gives joint
waypoints from such a pose out to clearance >= margin + ESCAPE_SLACK whose every sample
(SAMPLE_STEP apart) keeps the clearance the links were found at and the margin (plus
OTHERS_SLACK) from the others:

1. back along the recent setpoints (the way the arm came, clear before the obstacle was
   known), in straight legs of at most LEG_POINTS of them;
2. else a greedy climb on the clearance itself: each leg tries the clearance gradient's
   direction (joint-time metric, weights v_max^2) and every joint on its own, both ways, in
   steps of STEP_TIMES at full joint speed, and takes the step that ends highest.

Joint vectors in model order (m, rad); clearances in m.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from snake_description.model import RobotModel

from .collision import CollisionWorld

#: m of clearance on top of the margin where an escape ends (room for the look-ahead)
ESCAPE_SLACK = 2e-3
#: m a checked setpoint may fall below the clearance the links were found at inside the
#: margin (the setpoints fall between an escape's samples)
FLOOR_DIP = 5e-5
#: m on top of the margin an escape keeps from the other obstacles (room for the
#: checks' look-ahead while closing in)
OTHERS_SLACK = 1e-3
#: joint-time s (at full joint speed) between the clearance samples of a leg
SAMPLE_STEP = 5e-4
#: recent setpoints a retracing leg may skip at most
LEG_POINTS = 8
#: s at full joint speed of the steps a climbing leg tries
STEP_TIMES = (0.005, 0.01, 0.02, 0.04, 0.08)
#: climbing legs at most
MAX_LEGS = 80
#: rad or m of the central differences of the gradient
GRADIENT_STEP = 1e-6


def obstacles_outside(model: RobotModel, world: CollisionWorld, q: np.ndarray,
                      margin: float) -> CollisionWorld | None:
    """
    Return a CollisionWorld of the obstacles of `world` whose margin q keeps, or None.

    The same kind of world as `world` (compiled or not); None when q is inside the margin
    of every obstacle.
    """
    keep = [o for o in world.obstacles
            if CollisionWorld(model, (o,), compiled=False).clearance(q[None]).distance[0]
            >= margin]
    if not keep:
        return None
    return CollisionWorld(model, keep, margin=margin, compiled=world.compiled)


def clearance_gradient(model: RobotModel, world: CollisionWorld, q: np.ndarray) -> np.ndarray:
    """Return d clearance / dq (6,) at q by central differences (one-sided at a limit)."""
    n = q.size
    step = np.eye(n) * GRADIENT_STEP
    Q = np.clip(np.vstack([q + step, q - step]), model.lower, model.upper)
    c = world.clearance(Q).distance
    span = (Q[:n] - Q[n:]).diagonal()
    return np.where(span > 0.0, (c[:n] - c[n:]) / np.where(span > 0.0, span, 1.0), 0.0)


class _Rule:
    """Whether samples keep the floor (world) and the margin (others)."""

    def __init__(self, world: CollisionWorld, others: CollisionWorld | None, floor: float,
                 margin: float):
        self.world, self.others, self.floor, self.margin = world, others, floor, margin

    def kept(self, Q: np.ndarray) -> tuple[bool, float]:
        """(every sample of Q (K, 6) kept, the last sample's clearance m)."""
        c = self.world.clearance(Q).distance
        ok = bool(c.min() >= self.floor)
        if ok and self.others is not None:
            keep = self.margin + OTHERS_SLACK
            ok = bool(self.others.clearance(Q, cap=keep + 1e-3).distance.min() >= keep)
        return ok, float(c[-1])


def _leg_samples(a: np.ndarray, b: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Return the samples (K, 6) of the straight leg a -> b, b included, SAMPLE_STEP apart."""
    k = max(1, int(np.ceil(float(np.max(np.abs(b - a) / v)) / SAMPLE_STEP)))
    return a + np.arange(1, k + 1)[:, None] / k * (b - a)


def _retrace(rule: _Rule, q: np.ndarray, history: Sequence[np.ndarray], v: np.ndarray,
             goal: float) -> list[np.ndarray] | None:
    """Legs back along history (oldest first) to a pose >= goal, or None."""
    if not len(history):
        return None
    H = np.asarray(history, float)[::-1]
    out = np.nonzero(rule.world.clearance(H).distance >= goal)[0]
    if not out.size:
        return None
    H = H[:out[0] + 1]
    path, at, i = [], q, 0
    while i < len(H):
        # the farthest of the next LEG_POINTS poses a straight leg from `at` reaches
        for j in range(min(len(H), i + LEG_POINTS) - 1, i - 1, -1):
            if rule.kept(_leg_samples(at, H[j], v))[0]:
                break
        else:
            return None
        at = H[j].copy()
        path.append(at)
        i = j + 1
    return path


def _climb(model: RobotModel, rule: _Rule, q: np.ndarray, v: np.ndarray,
           goal: float) -> list[np.ndarray] | None:
    """Greedy climbing legs from q to a pose >= goal (module docstring), or None."""
    lo, hi = model.lower, model.upper
    path: list[np.ndarray] = []
    c0 = float(rule.world.clearance(q[None]).distance[0])
    for _ in range(MAX_LEGS):
        if c0 >= goal:
            return path
        d = v ** 2 * clearance_gradient(model, rule.world, q)
        top = float(np.max(np.abs(d) / v))
        dirs = [np.diag(v), -np.diag(v)] + ([(d / top)[None]] if top > 0.0 else [])
        best, best_c = None, c0
        for u in np.vstack(dirs):
            for t in STEP_TIMES:
                end = q + t * u
                if np.any(end < lo) or np.any(end > hi):
                    break
                kept, c = rule.kept(_leg_samples(q, end, v))
                if not kept:
                    break
                if c > best_c:
                    best, best_c = end, c
        if best is None:
            return None
        q, c0 = best, best_c
        path.append(q)
    return path if c0 >= goal else None


def escape_path(model: RobotModel, world: CollisionWorld, q: np.ndarray,
                velocity_limit: np.ndarray, margin: float, floor: float,
                history: Sequence[np.ndarray] = (),
                others: CollisionWorld | None = None) -> list[np.ndarray] | None:
    """
    Return joint waypoints from q to clearance >= margin + ESCAPE_SLACK (m), or None.

    Every sample keeps clearance >= floor (m, the clearance the links were found at) in
    `world` and the margin from `others` (obstacles_outside; None: none). history: recent
    setpoints, oldest first. [] when q already keeps margin + ESCAPE_SLACK; None when
    neither way finds one (module docstring).
    """
    v = np.asarray(velocity_limit, float)
    goal = margin + ESCAPE_SLACK
    if float(world.clearance(q[None]).distance[0]) >= goal:
        return []
    rule = _Rule(world, others, floor, margin)
    path = _retrace(rule, q, history, v, goal)
    return path if path is not None else _climb(model, rule, q, v, goal)
