"""
A way out of the clearance margin for teleoperation (no rclpy).

An obstacle set can arrive, or change, while the links are already inside its margin: the
obstacle node started after the motion, or an update put an obstacle onto the arm. No
candidate keeps the margin then, and the goal could never be reached. Inside the margin the
teleop cycle keeps a floor instead: the lowest clearance the setpoints have had since they
entered it, less FLOOR_DIP (teleop_checks.Checker.set_floor), so the links never go deeper
than they already were. `escape_path` gives joint waypoints from such a pose out to
clearance >= margin + ESCAPE_SLACK that keep the floor at every sample (SAMPLE_STEP apart):

1. back along the recent setpoints (the way the arm came, clear before the obstacle was
   known), in as few straight legs as keep the floor;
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
#: m a setpoint inside the margin may fall below the lowest clearance it had there (the
#: setpoints fall between an escape's samples)
FLOOR_DIP = 5e-5
#: joint-time s (at full joint speed) between the clearance samples of a leg
SAMPLE_STEP = 5e-4
#: s at full joint speed of the steps a climbing leg tries
STEP_TIMES = (0.005, 0.01, 0.02, 0.04, 0.08)
#: climbing legs at most
MAX_LEGS = 80
#: rad or m of the central differences of the gradient
GRADIENT_STEP = 1e-6


def clearance_gradient(model: RobotModel, world: CollisionWorld, q: np.ndarray) -> np.ndarray:
    """Return d clearance / dq (6,) at q by central differences (one-sided at a limit)."""
    n = q.size
    step = np.eye(n) * GRADIENT_STEP
    Q = np.clip(np.vstack([q + step, q - step]), model.lower, model.upper)
    c = world.clearance(Q).distance
    span = (Q[:n] - Q[n:]).diagonal()
    return np.where(span > 0.0, (c[:n] - c[n:]) / np.where(span > 0.0, span, 1.0), 0.0)


def _leg_samples(a: np.ndarray, b: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Return the samples (K, 6) of the straight leg a -> b, b included, SAMPLE_STEP apart."""
    k = max(1, int(np.ceil(float(np.max(np.abs(b - a) / v)) / SAMPLE_STEP)))
    return a + np.arange(1, k + 1)[:, None] / k * (b - a)


def _retrace(world: CollisionWorld, q: np.ndarray, history: Sequence[np.ndarray],
             v: np.ndarray, floor: float, goal: float) -> list[np.ndarray] | None:
    """Legs back along history (newest first) to a pose >= goal, keeping floor, or None."""
    if not len(history):
        return None
    H = np.asarray(history, float)[::-1]
    c = world.clearance(H).distance
    out = np.nonzero(c >= goal)[0]
    if not out.size:
        return None
    H = H[:out[0] + 1]
    path, at = [], q
    i = 0
    while i < len(H):
        # the farthest pose along the way that a straight leg from `at` reaches at the floor
        for j in range(len(H) - 1, i - 1, -1):
            if world.clearance(_leg_samples(at, H[j], v)).distance.min() >= floor:
                break
        else:
            return None
        at = H[j].copy()
        path.append(at)
        i = j + 1
    return path


def _climb(model: RobotModel, world: CollisionWorld, q: np.ndarray, v: np.ndarray,
           floor: float, goal: float) -> list[np.ndarray] | None:
    """Greedy climbing legs from q to a pose >= goal keeping floor (module docstring), or None."""
    lo, hi = model.lower, model.upper
    path: list[np.ndarray] = []
    c0 = float(world.clearance(q[None]).distance[0])
    for _ in range(MAX_LEGS):
        if c0 >= goal:
            return path
        d = v ** 2 * clearance_gradient(model, world, q)
        top = float(np.max(np.abs(d) / v))
        dirs = [np.diag(v), -np.diag(v)] + ([(d / top)[None]] if top > 0.0 else [])
        best, best_c = None, c0
        for u in np.vstack(dirs):
            for t in STEP_TIMES:
                end = q + t * u
                if np.any(end < lo) or np.any(end > hi):
                    break
                c = world.clearance(_leg_samples(q, end, v)).distance
                if c.min() < floor:
                    break
                if c[-1] > best_c:
                    best, best_c = end, float(c[-1])
        if best is None:
            return None
        q, c0 = best, best_c
        path.append(q)
    return path if c0 >= goal else None


def escape_path(model: RobotModel, world: CollisionWorld, q: np.ndarray,
                velocity_limit: np.ndarray, margin: float, floor: float,
                history: Sequence[np.ndarray] = ()) -> list[np.ndarray] | None:
    """
    Return joint waypoints from q to clearance >= margin + ESCAPE_SLACK keeping floor (m).

    history: recent setpoints, oldest first. [] when q already keeps margin + ESCAPE_SLACK;
    None when neither way finds one (module docstring).
    """
    v = np.asarray(velocity_limit, float)
    goal = margin + ESCAPE_SLACK
    if float(world.clearance(q[None]).distance[0]) >= goal:
        return []
    path = _retrace(world, q, history, v, floor, goal)
    return path if path is not None else _climb(model, world, q, v, floor, goal)
