"""
The motions of teleoperation: the tip line, the joint line and the speed search (no rclpy).

- `Line`: the tip's straight path p(s) = anchor + s u (base_link, s in m, speed in m/s);
- `JointLine`: a straight joint-space motion q(l) = start + l (goal - start), l in [0, 1];
- `LineSearch`: one cycle on a line, the fastest of a list of speeds (m/s) whose setpoint
  passes every check (teleop_checks.Checker), by the least-joint-time step from the
  setpoint, the IK family member next to it or the guide's seed (teleop_guide.Guide).

Joint vectors in model order (m, rad).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from snake_description.model import RobotModel
from snake_kinematics import solve, UnreachableError
from snake_kinematics.solver import solver_of

from .teleop_checks import Checker
from .teleop_config import JOINT_LIMITS, TeleopConfig, WORKSPACE

#: bisection steps between a passing and a failing speed
REFINE = 2


def norm(v: np.ndarray) -> float:
    """Return the length of a vector (numpy.linalg.norm's arithmetic: sqrt(v . v))."""
    return math.sqrt(v @ v)


def braking_speed(a: float, dt: float, dist: float) -> float:
    """
    Return the largest speed (per s) from which braking covers `dist`.

    Steps decelerating by a dt per cycle of dt s (a per s^2) cover at most `dist` from it
    (units of dist, e.g. m or the joint line's fraction).
    """
    if dist <= 0.0:
        return 0.0
    a_dt = a * dt
    return a_dt * (math.sqrt(0.25 + 2.0 * dist / (a_dt * dt)) - 0.5)


class Line:
    """The tip's current straight path: p(s) = anchor + s u, s in m, speed in m/s."""

    def __init__(self, anchor: np.ndarray, u: np.ndarray, speed: float = 0.0):
        self.anchor, self.u, self.s, self.speed = anchor.copy(), u.copy(), 0.0, float(speed)

    def point(self, s: float) -> np.ndarray:
        """Return the line's point at parameter s (m): (3,) m."""
        return self.anchor + s * self.u

    def parameter(self, p: np.ndarray) -> float:
        """Return the line parameter of the foot of point p (3,) m: s in m."""
        return float((p - self.anchor) @ self.u)


class JointLine:
    """A straight joint-space motion q(l) = start + l (goal - start), l in [0, 1]."""

    def __init__(self, start: np.ndarray, goal: np.ndarray, cfg: TeleopConfig):
        self.start, self.goal, self.delta = start.copy(), goal.copy(), goal - start
        big = np.abs(self.delta) > 0
        scale = np.abs(self.delta[big])
        # 2 % below the limits: the braking curve then passes the checks' safety factor
        if big.any():
            self.v_max = float(np.min(cfg.velocity_limit[big] / scale)) * 0.98   # per s
            self.a_max = float(np.min(cfg.acceleration_limit[big] / scale)) * 0.98  # per s^2
        else:
            self.v_max = self.a_max = math.inf
        self.lam, self.speed, self.stop = 0.0, 0.0, False

    def point(self, lam: float) -> np.ndarray:
        """Return the configuration at fraction lam (the goal itself from 1 on)."""
        return self.goal.copy() if lam >= 1.0 else self.start + lam * self.delta


@dataclass
class LineStep:
    """
    A passing setpoint on the line.

    q: the setpoint; plan (n, 6): its verified braking sequence; point: its tip (3,) m;
    landed: it is the goal; speed: the speed tried (m/s).
    """

    q: np.ndarray
    plan: np.ndarray
    point: np.ndarray
    landed: bool
    speed: float


class LineSearch:
    """
    The speed search of a cycle on a line (teleop.py's module docstring, steps 2-3).

    Keeps which method made the last setpoint (the family IK or the local step): that one
    is tried first, since switching changes the null-space motion.
    """

    def __init__(self, model: RobotModel, checker: Checker):
        self.model, self.checker = model, checker
        self.family_first = False
        solver = solver_of(model)
        # the whole search in one compiled call (Checker.search_line) where it can be
        self.ik_arrays = solver.fast_arguments() if checker.compiled and solver.compiled \
            else None

    def search(self, speeds, q, qd, line: Line, goal, to_goal: bool, guide, key):
        """
        Find the fastest passing speed of a cycle on the line.

        The fastest of `speeds` (m/s; refined towards the next faster one) whose setpoint
        after q (velocity qd) passes every check: (LineStep or None, the last failure kind).
        goal: the target (3,) m or None; to_goal: the line ends at it; guide: the line's
        teleop_guide.Guide or None; key: what the line was made for.
        """
        failure = None
        best = None
        start = 0
        if self.ik_arrays is not None and not (guide is not None and guide.key == key):
            # compiled: the first speed (it usually passes) by one call, the rest by one call
            first = self.try_speed(speeds[0], q, qd, line, goal, to_goal, guide, key)
            if not isinstance(first, str):
                return first, None
            failure, start = first, 1
            if len(speeds) > 1:
                r = self.checker.search_line(speeds, 1, q, qd, line, goal, to_goal,
                                             self.family_first, self.ik_arrays)
                if r is not None:
                    found, q_c, plan, point, landed, speed, kind, family = r
                    self.family_first = family
                    best = LineStep(q_c, plan, point, landed, speed) if found else None
                    return best, kind or failure
        for i in range(start, len(speeds)):
            sp = speeds[i]
            result = self.try_speed(sp, q, qd, line, goal, to_goal, guide, key)
            if isinstance(result, str):
                failure = result
                continue
            best = result
            if i > 0 and speeds[i - 1] > sp:      # refine between this and the failed one above
                lo, hi = sp, speeds[i - 1]
                for _ in range(REFINE):
                    mid = 0.5 * (lo + hi)
                    r = self.try_speed(mid, q, qd, line, goal, to_goal, guide, key)
                    if isinstance(r, str):
                        hi = mid
                    else:
                        lo, best = mid, r
            break
        return best, failure

    def try_speed(self, sp: float, q, qd, line: Line, goal, to_goal: bool, guide, key):
        """Try one speed sp (m/s) on the line: a LineStep, or the failure kind."""
        dt = self.checker.dt
        land = to_goal and sp * dt >= (line.parameter(goal) - line.s)
        p = goal.copy() if land else line.point(line.s + sp * dt)
        failure = None
        if guide is not None and guide.key == key:
            s_new = line.parameter(p)
            if guide.covers(s_new):
                q_c, plan, kind = self.checker.try_point(guide.follow(q, line.s, s_new), p, 8, q,
                                                         qd, line)
                if q_c is not None and kind is None:
                    self.family_first = False
                    return LineStep(q_c, plan, p, land, sp)
                return kind or 'velocity'
        for family in ((True, False) if self.family_first else (False, True)):
            if family:
                q_c = self.family_ik(p, q)
                if isinstance(q_c, str):
                    failure = failure or q_c
                    continue
                plan, kind = self.checker.verify(q_c, q, qd, line)
            else:
                # least-joint-time Gauss-Newton from the setpoint onto p (exact to 1e-12 m),
                # or None where it does not converge (singular poses: the family IK then)
                q_c, plan, kind = self.checker.try_point(q, p, 6, q, qd, line)
                if q_c is None:
                    continue
            if kind is None:
                self.family_first = family
                return LineStep(q_c, plan, p, land, sp)
            failure = failure or kind
        return failure or 'velocity'

    def family_ik(self, p: np.ndarray, q: np.ndarray):
        """Return the exact IK family member at tip p closest to q, or the failure reason."""
        try:
            return solve(self.model, p, seed=q).q
        except UnreachableError as e:
            return WORKSPACE if e.reason in ('out_of_reach', 'inside_core') else JOINT_LIMITS
