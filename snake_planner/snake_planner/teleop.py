"""
Teleoperation core: operator tip commands to joint setpoints (no rclpy, no messages).

Teleoperation core (no rclpy, no messages): turns operator tip commands into joint setpoints on a
fixed time grid (one every 1 / rate_hz s), with the tip speed cap, the tip path, joint limits and
clearance as hard bounds on what is sent.

Inputs (all base_link, SI, times in ns):
- `command_velocity(v, t_ns)`: tip velocity (m/s), valid for `command_timeout` s;
- `command_target(p, t_ns)`: an absolute tip goal (m); a re-sent or moving goal is a goal
  update (the motion goes on, never restarts its ramp);
- `command_master(m, t_ns)` + `set_clutch(engaged)`: a master handle (see teleop_master.py:
  clutch, motion scaling, tremor filter); its goals are goal updates too;
- `set_joint_state(q)`: the measured joints (used while idle, to start from the real pose);
- `set_obstacles(obstacles)`: the obstacle set clearance is kept from.

How each cycle is made (dt = 1 / rate_hz):
1. The tip moves along a straight line: from where it is to the goal (targets, master), or
   along the commanded direction (velocity). The line is fixed while moving; a new direction
   re-anchors it at once only if the velocity kink is under half a cycle of tip acceleration,
   otherwise the tip first brakes to rest on the old line, then starts on the new one.
2. The speed s' along the line follows the wanted speed (cmd speed, or the braking curve to
   the goal) within `tip_acceleration`, never above `max_tip_speed`.
3. The candidate setpoint is the exact IK (snake_kinematics.solve, seeded with the current
   setpoint: the same family member, continuously) of the line point s + s' dt. It is sent
   only if it passes every check: joint position, velocity and acceleration limits, the
   tip step |FK(q') - FK(q)| <= max_tip_speed dt, clearance >= margin, and a verified stop
   from it: the joint-space braking sequence (every joint decelerated together within its
   acceleration limit) keeps all of the above, stays within 0.05 mm of the line and stops
   the tip within 0.4 mm (so a turn, which brakes first, overshoots the old line by less).
   Otherwise s' is lowered (the whole motion slowed, the path kept) and tried again.
4. If no speed passes, the verified braking sequence of the last sent setpoint is followed
   (it always passes, by construction), so the stream never jumps and the tip stops.
5. Targets that the line cannot reach (blocked by the workspace, the end of a family member
   at a joint limit, a singular pose such as the stretched q = 0, or stalled) are reached in
   joint space instead, from rest: a straight joint line to the goal's IK family member
   closest to the current setpoint (clearance-keeping when there are obstacles), with the
   same checks except the line one (status `joint_space`). Unreachable goals are replaced by
   the nearest reachable point (status `unreachable`).
6. Status: the reason of the cycle; whenever the tip makes less than a tenth of the
   commanded progress over 0.2 s it is `singular` or `stalled` (or the blocking reason),
   never `ok`.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math
from typing import Sequence

import numpy as np
from snake_description.model import RobotModel
from snake_kinematics import solve, UnreachableError

from .collision import CollisionWorld
from .obstacles import Obstacle
from .teleop_guide import Guide, nearest_chain_clear, plan_line_guide, project, transition_guide
from .teleop_master import MasterInput
from .tip_kinematics import tip_jacobian, tip_positions

#: Reasons a cycle reports ('ok' while moving as commanded, 'idle' when at rest).
OK, IDLE, TIMEOUT, WORKSPACE, JOINT_LIMITS, CLEARANCE = (
    'ok', 'idle', 'timeout', 'workspace_boundary', 'joint_limits', 'clearance')
SINGULAR, STALLED, JOINT_SPACE, UNREACHABLE, CLUTCH, MEMBER_CHANGE = (
    'singular', 'stalled', 'joint_space', 'unreachable', 'clutch_released', 'member_change')
#: a command arrived: its motion starts from rest (a target's line and guide are planned)
PLANNING = 'planning'
REASONS = (OK, IDLE, TIMEOUT, WORKSPACE, JOINT_LIMITS, CLEARANCE, SINGULAR, STALLED, JOINT_SPACE,
           UNREACHABLE, CLUTCH, MEMBER_CHANGE, PLANNING)
#: reasons a goal is given up with; they stay (also at rest) until the next command
GIVE_UP = (STALLED, CLEARANCE, JOINT_LIMITS, WORKSPACE, SINGULAR, 'out_of_reach', 'inside_core')

PLAN_TOLERANCE = 5e-5      # m: a braking sequence stays this close to the line
STOP_DISTANCE = 4e-4       # m: ... and stops the tip within this distance (a turn's overshoot)
STALL_WINDOW = 0.2         # s: progress is judged over this window
STALL_RATIO = 0.1          # below this fraction of the commanded progress: singular / stalled
_GROWTH = (4.0, 2.0, 1.4, 1.15, 1.0)   # tried relative to the last speed, when below nominal
_FRACTIONS = (1.0, 0.85, 0.6, 0.4, 0.25, 0.12, 0.05, 0.02, 1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5,
              1e-5)
_MAX_CATCH_UP = 500        # grid cycles caught up while moving (a longer stall skips ahead);
#                            at rest a late call skips ahead at once (no burst of setpoints)
_RESYNC_TIME = 5e-3        # s: see set_joint_state
_REFINE = 2                # bisection steps between a passing and a failing speed
_SAFETY = 1.0 - 1e-6       # checks keep this relative distance from every bound
_KINK = 0.5                # a direction change re-anchors while moving if dv <= this * a dt
_SLOW_KINDS = ('velocity', 'acceleration', 'tip_speed', 'line')   # checks that only slow a step


@dataclass(frozen=True)
class TeleopConfig:
    """
    Configuration of the teleoperation core (units per field below).

    rate_hz: control rate; max_tip_speed (m/s); tip_acceleration (m/s^2); command_timeout (s,
    velocity commands and master samples); margin: clearance to keep (m); target_tolerance:
    distance at which a target counts as reached (m); velocity_limit / acceleration_limit: per
    joint (model order, SI); motion_scale: master-to-tip scaling; tremor_cutoff_hz: the
    master's low-pass cut-off (Hz).
    """

    rate_hz: float
    max_tip_speed: float
    tip_acceleration: float
    command_timeout: float
    margin: float
    target_tolerance: float
    velocity_limit: np.ndarray
    acceleration_limit: np.ndarray
    motion_scale: float = 0.2
    tremor_cutoff_hz: float = 4.0

    @classmethod
    def for_model(cls, model: RobotModel, **overrides) -> 'TeleopConfig':
        """
        Return the defaults for a model, with `overrides` applied.

        Defaults: 100 Hz, 0.02 m/s, 0.5 m/s^2, 0.1 s, the model's margin and limits, master
        scaling 0.2 (5:1) and a 4 Hz tremor filter.
        """
        values = {'rate_hz': 100.0, 'max_tip_speed': 0.02, 'tip_acceleration': 0.5,
                  'command_timeout': 0.1, 'margin': float(model.clearance_margin),
                  'target_tolerance': 1e-5,
                  'velocity_limit': np.asarray(model.velocity_limit, float),
                  'acceleration_limit': np.asarray(model.acceleration_limit, float)}
        values.update(overrides)
        return cls(**values)


@dataclass(frozen=True)
class TeleopStep:
    """
    One grid cycle's output.

    One grid cycle's output: t_ns its time, joint setpoint q (model order, m/rad), its velocity
    qd (m/s, rad/s; the step from the previous setpoint over dt), the tip velocity (3,) m/s of
    that step, the reason (one of REASONS) and the clearance of q (m, inf without obstacles).
    """

    t_ns: int
    q: np.ndarray
    qd: np.ndarray
    tip_velocity: np.ndarray
    reason: str
    clearance: float


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 0.0 else np.zeros(3)


def _braking_speed(a: float, dt: float, dist: float) -> float:
    """Largest speed from which steps decelerating by a*dt per cycle cover `dist` (m)."""
    if dist <= 0.0:
        return 0.0
    a_dt = a * dt
    return a_dt * (math.sqrt(0.25 + 2.0 * dist / (a_dt * dt)) - 0.5)


class _Line:
    """The tip's current straight path: p(s) = anchor + s u, s in m, speed in m/s."""

    def __init__(self, anchor: np.ndarray, u: np.ndarray, speed: float = 0.0):
        self.anchor, self.u, self.s, self.speed = anchor.copy(), u.copy(), 0.0, float(speed)

    def point(self, s: float) -> np.ndarray:
        return self.anchor + s * self.u

    def distance(self, P: np.ndarray) -> np.ndarray:
        d = np.atleast_2d(P) - self.anchor
        return np.linalg.norm(d - np.outer(d @ self.u, self.u), axis=1)


class _JointLine:
    """A straight joint-space motion q(l) = start + l (goal - start), l in [0, 1]."""

    def __init__(self, start: np.ndarray, goal: np.ndarray, cfg: 'TeleopConfig'):
        self.start, self.goal, self.delta = start.copy(), goal.copy(), goal - start
        big = np.abs(self.delta) > 0
        scale = np.abs(self.delta[big])
        # 2 % below the limits: the braking curve then passes the checks' safety factor
        if big.any():
            self.v_max = float(np.min(cfg.velocity_limit[big] / scale)) * 0.98
            self.a_max = float(np.min(cfg.acceleration_limit[big] / scale)) * 0.98
        else:
            self.v_max = self.a_max = math.inf
        self.lam, self.speed, self.stop = 0.0, 0.0, False

    def point(self, lam: float) -> np.ndarray:
        return self.goal.copy() if lam >= 1.0 else self.start + lam * self.delta


class TeleopCore:
    """The teleoperation state machine of one robot (see the module docstring)."""

    def __init__(self, model: RobotModel, config: TeleopConfig):
        self.model, self.config = model, config
        self.world = CollisionWorld(model, (), margin=config.margin)
        self.period_ns = int(round(1e9 / config.rate_hz))
        self.dt = self.period_ns * 1e-9
        self.master = MasterInput(config.motion_scale, config.tremor_cutoff_hz)
        self.q: np.ndarray | None = None      # last setpoint (None until a joint state)
        self.qd: np.ndarray | None = None
        self.reason = IDLE
        self._t: int | None = None            # grid time of self.q (None while idle)
        self._plan: list[np.ndarray] = []     # verified braking sequence after self.q
        self._mode: str | None = None         # 'velocity', 'target', 'master' or None
        self._cmd_v, self._cmd_t = np.zeros(3), None
        self._goal: np.ndarray | None = None
        self._goal_version = self._checked_version = 0
        self._goal_note: str | None = None    # UNREACHABLE while heading for a nearest point
        self._line: _Line | None = None
        self._line_key = None                 # what the line was made for (goal or direction)
        self._joint: _JointLine | None = None
        self._event: str | None = None        # TIMEOUT / CLUTCH / a give-up reason, until idle
        self._window: deque = deque()         # (t, commanded progress, actual progress) per cycle
        self._want_joint = False              # brake to rest, then move in joint space
        self._w = np.asarray(config.velocity_limit, float) ** 2
        self._blocked_at, self._blocked_kind = None, None   # a static blocked state and its reason
        self._family_first = False
        self._guide: Guide | None = None      # the seed path the line runs through, if any
        self._gave_up: str | None = None      # why the last goal was given up, until a command
        self._planned_for = None              # the goal version a blocked line was planned for

    # --- inputs ------------------------------------------------------------------------------

    def set_joint_state(self, q: np.ndarray) -> None:
        """
        Measured joints.

        The first one is the setpoint; later, while idle, they replace it only if the robot
        was moved (by more than a joint covers in `_RESYNC_TIME` at full speed), so a robot
        still settling onto the last setpoint never makes the stream jump.
        """
        q = np.clip(np.asarray(q, float), self.model.lower, self.model.upper)
        tol = self.config.velocity_limit * _RESYNC_TIME
        moved = self.q is not None and np.any(np.abs(q - self.q) > tol)
        if self.q is None or (self.idle and moved):
            self.q, self.qd = q, np.zeros(self.model.n_joints)
            self._plan = []

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """Set the obstacles to keep `margin` from (replaces the previous set)."""
        self.world = CollisionWorld(self.model, obstacles, margin=self.config.margin)

    def command_velocity(self, v: np.ndarray, t_ns: int) -> None:
        """
        Command a tip velocity.

        Tip velocity (3,) m/s in base_link, valid for `command_timeout` s; replaces a
        target or master goal.
        """
        v = np.asarray(v, float)
        speed = float(np.linalg.norm(v))
        if speed > self.config.max_tip_speed:
            v = v * (self.config.max_tip_speed / speed)
        self._mode, self._cmd_v, self._cmd_t, self._event = 'velocity', v, int(t_ns), None
        self._gave_up = None
        self._goal, self._want_joint = None, False
        if self._joint is not None:
            self._joint.stop = True              # a joint-space motion brakes on its own path

    def command_target(self, p: np.ndarray, t_ns: int) -> None:
        """Absolute tip goal (3,) m in base_link (a goal update when one is active)."""
        self._mode, self._event, self._gave_up = 'target', None, None
        self._set_goal(np.asarray(p, float))

    def set_clutch(self, engaged: bool, t_ns: int) -> None:
        """
        Engage (True) or release (False) the master clutch.

        Master clutch: engaged, the tip follows the master (offset taken anew at the next
        sample); released, the tip brakes to rest and holds.
        """
        self.master.set_clutch(engaged)
        if not engaged and self._mode == 'master':
            self._drop_goal(CLUTCH)

    def command_master(self, m: np.ndarray, t_ns: int) -> None:
        """One master-handle position sample (3,) m (see teleop_master.py)."""
        if self.q is None:
            return
        if self._mode != 'master':
            self.master.release_offset()
        goal = self.master.goal(m, t_ns, self._current_tip())
        self._mode = 'master'
        if goal is None:
            self._drop_goal(CLUTCH)
            return
        self._event = self._gave_up = None
        self._set_goal(goal)

    def _drop_goal(self, event: str) -> None:
        """Stop following the goal: the tip brakes to rest (a joint-space motion on its path)."""
        self._goal, self._event, self._want_joint = None, event, False
        if self._joint is not None:
            self._joint.stop = True

    def _give_up(self, reason: str) -> None:
        """Drop the goal for good: the reason stays (also at rest) until the next command."""
        self._goal, self._event, self._gave_up, self._want_joint = None, reason, reason, False
        self._guide = None

    def _current_tip(self) -> np.ndarray:
        return tip_jacobian(self.model, self.q)[0]

    def _set_goal(self, p: np.ndarray) -> None:
        if self._goal is None or np.any(p != self._goal):
            self._goal = p.copy()
            self._goal_version += 1

    def _check_goal(self) -> None:
        """
        Check a new goal once for reachability.

        Once per new goal (at the next cycle, not per sample): an unreachable goal is
        replaced by the nearest reachable point (status 'unreachable').
        """
        if self._goal is None or self._checked_version == self._goal_version:
            return
        self._goal_note = None
        try:
            solve(self.model, self._goal, seed=self.q)
        except UnreachableError as e:
            if e.nearest_point is not None:
                self._goal, self._goal_note = np.asarray(e.nearest_point, float), UNREACHABLE
                self._goal_version += 1
            else:
                self._give_up(e.reason)
        self._checked_version = self._goal_version

    @property
    def at_rest(self) -> bool:
        """Tell whether the last setpoint is at rest (no velocity, no braking left)."""
        return not self._plan and (self.qd is None or not np.any(self.qd))

    @property
    def gave_up(self) -> str | None:
        """Return the reason the last goal was stopped short with (None: not given up)."""
        return self._gave_up

    @property
    def idle(self) -> bool:
        """At rest with nothing commanded (the setpoint then follows the measured joints)."""
        return self._t is None

    # --- the grid ------------------------------------------------------------------------------

    def step(self, t_ns: int) -> list[TeleopStep]:
        """Every grid cycle due by t_ns (usually one; none while idle or before the next)."""
        if self.q is None:
            return []
        out: list[TeleopStep] = []
        if self._t is None:
            if not self._wants_motion(t_ns):
                self.reason = self._gave_up or IDLE
                return out
            # a motion starts with one setpoint at rest, at once: its grid begins here (a
            # target's line and guide are made first: the cycles after it are then caught up)
            self._prepare_line(t_ns)
            self._t = int(t_ns)
            self._window.clear()
            # at rest, commanded: never 'idle' (the next cycle says how it goes on)
            out.append(self._emit(self.q, self.q, PLANNING))
            return out
        moving = bool(self._plan) or bool(np.any(self.qd)) or self._joint is not None
        if not moving and t_ns - self._t > 2 * self.period_ns:
            # at rest (e.g. after planning a guide): a gap in the stamps moves nothing
            self._t = int(t_ns) - self.period_ns
        elif t_ns - self._t > _MAX_CATCH_UP * self.period_ns:
            self._t = int(t_ns) - self.period_ns * _MAX_CATCH_UP
        while self._t is not None and self._t + self.period_ns <= t_ns:
            out.append(self._cycle(self._t + self.period_ns))
        return out

    def wants_motion(self, t_ns: int) -> bool:
        """
        Whether a command asks for motion at t_ns (ns).

        A fresh nonzero velocity, or a goal farther than target_tolerance from the tip; False
        before any joint state.
        """
        return self.q is not None and self._wants_motion(t_ns)

    def _wants_motion(self, t_ns: int) -> bool:
        if self._mode == 'velocity':
            t_cmd = self._cmd_t
            fresh = t_cmd is not None and (t_ns - t_cmd) * 1e-9 <= self.config.command_timeout
            return fresh and bool(np.any(self._cmd_v))
        if self._mode in ('target', 'master') and self._goal is not None:
            dist = float(np.linalg.norm(self._goal - self._current_tip()))
            return dist > self.config.target_tolerance
        return False

    def _emit(self, q_prev: np.ndarray, q: np.ndarray, reason: str) -> TeleopStep:
        c = float(self.world.clearance(q[None]).distance[0]) if self.world.obstacles else math.inf
        tips = tip_positions(self.model, np.stack([q_prev, q]))
        v = (tips[1] - tips[0]) / self.dt
        return TeleopStep(self._t, q.copy(), self.qd.copy(), v, reason, c)

    # --- one cycle -------------------------------------------------------------------------------

    def _wanted(self, t_ns: int, tip: np.ndarray):
        """Return (unit direction, wanted speed m/s, distance to go m or inf, line key)."""
        cfg = self.config
        if self._mode == 'velocity':
            if self._cmd_t is not None and (t_ns - self._cmd_t) * 1e-9 > cfg.command_timeout:
                self._cmd_t, self._cmd_v, self._event = None, np.zeros(3), TIMEOUT
            speed = float(np.linalg.norm(self._cmd_v))
            u = _unit(self._cmd_v)
            return u, speed, math.inf, (('v', tuple(u)) if speed > 0.0 else None)
        last = self.master.last_sample_ns
        if self._mode == 'master' and self._goal is not None and last is not None \
                and (t_ns - last) * 1e-9 > cfg.command_timeout:
            self._drop_goal(TIMEOUT)
            self.master.release_offset()
        self._check_goal()
        if self._goal is None:
            return np.zeros(3), 0.0, math.inf, None
        off = self._goal - tip
        dist = float(np.linalg.norm(off))
        if dist <= cfg.target_tolerance:
            return np.zeros(3), 0.0, 0.0, ('g', self._goal_version)
        return off / dist, cfg.max_tip_speed, dist, ('g', self._goal_version)

    def _cycle(self, t_ns: int) -> TeleopStep:
        cfg, dt = self.config, self.dt
        tip = self._current_tip()
        u_w, speed_w, dist, key = self._wanted(t_ns, tip)
        at_rest = not self._plan and not np.any(self.qd)
        if self._joint is not None:
            q_new, reason = self._joint_cycle()
        else:
            line = self._line
            if key is None or speed_w == 0.0 or self._want_joint:
                target_speed = 0.0
            elif line is None or self._line_key != key:
                kink = 0.0 if line is None else line.speed * float(np.linalg.norm(u_w - line.u))
                if at_rest or line is None or kink <= _KINK * cfg.tip_acceleration * dt:
                    speed = 0.0 if line is None or at_rest else line.speed
                    self._line = line = _Line(tip, u_w, speed)
                    self._line_key = key
                    self._guide = None
                    if at_rest and math.isfinite(dist) and self._mode == 'target':
                        self._guide = self._plan_guide(tip, u_w, dist, key)
                    target_speed = speed_w
                else:
                    target_speed = 0.0           # brake to rest on the old line, then turn
            else:
                target_speed = speed_w
            on_line = line is not None and self._line_key == key
            if on_line and math.isfinite(dist):
                along = float((self._goal - line.anchor) @ line.u) - line.s
                target_speed = min(target_speed, _braking_speed(cfg.tip_acceleration, dt, along))
            q_new, reason = self._line_cycle(target_speed, on_line and math.isfinite(dist))
        q_prev = self.q
        self.qd = (q_new - q_prev) / dt
        self.q = q_new
        self._t = t_ns
        self._progress(t_ns, tip, self._current_tip(), u_w, speed_w, dist, key)
        at_rest = not self._plan and not np.any(self.qd)
        reason = self._status(reason, key, at_rest)
        done = at_rest and self._joint is None and not self._wants_motion(t_ns)
        if done and self._goal_note == UNREACHABLE and self._goal is not None:
            # at the nearest reachable point, short of the goal: the reason stays
            reason = self._event = self._gave_up = UNREACHABLE
            self._goal_note = None
        self.reason = reason
        step = self._emit(q_prev, q_new, reason)
        if done:
            if self._mode == 'target':
                self._goal, self._mode = None, None
            self._line, self._want_joint, self._t = None, False, None      # idle from here
        return step

    def _line_cycle(self, target_speed: float, to_goal: bool) -> tuple[np.ndarray, str | None]:
        """Make the setpoint of a cycle on the line (the module docstring, steps 2-4)."""
        cfg, dt, line = self.config, self.dt, self._line
        if line is None:
            return self._fallback(None)
        a_dt = cfg.tip_acceleration * dt
        top = cfg.max_tip_speed * _SAFETY ** 2
        nominal = min(max(target_speed, line.speed - a_dt), line.speed + a_dt, top)
        if nominal == 0.0:
            speeds = [0.0]
        else:
            # the last speed first (a slowed motion usually keeps about it), then lower ones
            base = min(nominal, line.speed) if line.speed > 0.0 else nominal
            speeds = [nominal] + [base * g for g in _GROWTH if base * g < nominal]
            if nominal < line.speed:
                speeds = [nominal]   # braking: else the verified stop (short, on the line)
            else:
                speeds += [base * f for f in _FRACTIONS[1:]]
        at_rest = not self._plan and not np.any(self.qd)
        static = (id(line), line.s, nominal, to_goal, self.q.tobytes()) if at_rest else None
        if static is not None and static == self._blocked_at:
            return self._fallback(self._blocked_kind)   # the same state as last cycle: same answer
        best, failure = self._search(speeds, to_goal)
        if best is None and static is not None and self._guide is None \
                and failure not in (WORKSPACE, CLEARANCE):
            # the member of the setpoint ends here (a joint limit): change member on the line
            self._guide = transition_guide(self.model, self.world, self.q, line.anchor, line.u,
                                           line.s, self._w, self._line_key)
            if self._guide is not None:
                best, failure = self._search(speeds, to_goal)
        if best is None:
            self._blocked_at, self._blocked_kind = static, failure
            return self._fallback(failure)
        q_c, plan, p, land, sp = best
        self._plan = plan
        line.s, line.speed = float((p - line.anchor) @ line.u), 0.0 if land else sp
        guide = self._guide
        if guide is not None and line.s >= guide.s1 - 1e-12:
            self._guide = None                  # the guide's end: the line goes on from here
        if guide is not None and guide.kind == 'transition':
            return q_c, MEMBER_CHANGE
        # slowed by a boundary, a limit or an obstacle ahead: that is the reason
        return q_c, failure if failure in (WORKSPACE, JOINT_LIMITS, CLEARANCE) else None

    def _search(self, speeds, to_goal: bool):
        """
        Find the fastest passing speed of a cycle on the line.

        The fastest of `speeds` (refined towards the next faster one) whose setpoint passes
        every check: (best as _try_line gives it or None, the last failure kind).
        """
        failure = None
        best = None
        for i, sp in enumerate(speeds):
            result = self._try_line(sp, to_goal)
            if isinstance(result, str):
                failure = result
                continue
            best = result
            if i > 0 and speeds[i - 1] > sp:      # refine between this and the failed one above
                lo, hi = sp, speeds[i - 1]
                for _ in range(_REFINE):
                    mid = 0.5 * (lo + hi)
                    r = self._try_line(mid, to_goal)
                    if isinstance(r, str):
                        hi = mid
                    else:
                        lo, best = mid, r
            break
        return best, failure

    def _try_line(self, sp: float, to_goal: bool):
        """
        Try one speed on the line.

        (q, plan, point, landed, speed) of the line point reached at speed sp, or the
        failure kind.
        """
        line, dt = self._line, self.dt
        land = to_goal and sp * dt >= (float((self._goal - line.anchor) @ line.u) - line.s)
        p = self._goal.copy() if land else line.point(line.s + sp * dt)
        failure = None
        # the method that made the last setpoint first: switching changes the null-space motion
        methods = (self._local_ik, self._family_ik)
        if self._family_first:
            methods = methods[::-1]
        guide = self._guide
        if guide is not None and guide.key == self._line_key:
            s_new = float((p - line.anchor) @ line.u)
            if guide.covers(s_new):
                def guided(p, s=s_new):
                    return project(self.model, guide.follow(self.q, line.s, s), p, self._w)
                methods = (guided,)
        for method in methods:
            q_c = method(p)
            if isinstance(q_c, str):
                failure = failure or q_c
                continue
            if q_c is None:
                continue
            plan, kind = self._verify(q_c, line)
            if kind is None:
                self._family_first = method == self._family_ik
                return q_c, plan, p, land, sp
            failure = failure or kind
        return failure or 'velocity'

    def _family_ik(self, p: np.ndarray):
        """Return the exact IK family member closest to the setpoint, or the failure."""
        try:
            return solve(self.model, p, seed=self.q).q
        except UnreachableError as e:
            return WORKSPACE if e.reason in ('out_of_reach', 'inside_core') else JOINT_LIMITS

    def _local_ik(self, p: np.ndarray) -> np.ndarray | None:
        """
        Step onto tip p from the setpoint at least joint time.

        Least-joint-time Gauss-Newton from the setpoint onto tip p (exact to 1e-12 m),
        joints at a limit held there, or None where it does not converge (singular poses:
        then the family IK is used).
        """
        return project(self.model, self.q, p, self._w, iterations=6)

    def _fallback(self, failure: str | None) -> tuple[np.ndarray, str | None]:
        """Follow the verified braking sequence (or hold at rest)."""
        q_new = self._plan.pop(0) if self._plan else self.q.copy()
        if self._line is not None:
            tip = tip_positions(self.model, q_new)[0]
            s_new = float((tip - self._line.anchor) @ self._line.u)
            self._line.speed = (s_new - self._line.s) / self.dt if self._plan else 0.0
            self._line.s = s_new
        return q_new, failure

    def _joint_cycle(self) -> tuple[np.ndarray, str | None]:
        dt, jl = self.dt, self._joint
        remaining = 1.0 - jl.lam
        # the braking curve uses 60 % of the deceleration: the discrete landing step may need more
        braking = _braking_speed(0.6 * jl.a_max, dt, remaining)
        nominal = min(jl.speed + jl.a_max * dt, jl.v_max, braking)
        if jl.stop:
            if jl.speed <= 0.0 and not self._plan:
                self._joint = self._line = None
                return self.q.copy(), JOINT_SPACE
            nominal = max(0.0, jl.speed - jl.a_max * dt)
        failure = None
        speeds = [nominal * f for f in _FRACTIONS] if nominal > 0.0 else [0.0]
        if nominal < jl.speed:
            speeds += [jl.speed - jl.a_max * dt * g for g in (0.5, 0.25, 0.1)]
        if not jl.stop:
            speeds.append(remaining / dt)         # land now
        for sp in speeds:
            l_new = 1.0 if remaining <= sp * dt else jl.lam + sp * dt
            q_c = jl.point(l_new)
            plan, kind = self._verify(q_c, None)
            if kind is None:
                self._plan = plan
                jl.speed, jl.lam = (l_new - jl.lam) / dt, l_new
                if l_new >= 1.0 and not plan:
                    self._joint = self._line = None      # arrived: the line takes the rest
                    self._window.clear()
                return q_c, JOINT_SPACE
            failure = kind
        q_new, _ = self._fallback(None)
        dd = float(jl.delta @ jl.delta)
        if dd > 0.0:
            l_new = float((q_new - jl.start) @ jl.delta) / dd
            jl.speed, jl.lam = (l_new - jl.lam) / dt, l_new
        if not self._plan and np.allclose(q_new, self.q, rtol=0.0, atol=0.0):
            # stuck at rest: the goal is given up with the reason
            self._joint = self._line = None
            self._give_up(failure if failure in (CLEARANCE, JOINT_LIMITS) else STALLED)
        return q_new, failure

    def _verify(self, q_c: np.ndarray, line: _Line | None) -> tuple[list[np.ndarray], str | None]:
        """(braking sequence after q_c, None) if sending q_c keeps every bound, else ([], kind)."""
        cfg, dt, m = self.config, self.dt, self.model
        if np.any(q_c < m.lower) or np.any(q_c > m.upper):
            return [], JOINT_LIMITS
        qd_c = (q_c - self.q) / dt
        if np.any(np.abs(qd_c) > cfg.velocity_limit * _SAFETY):
            return [], 'velocity'
        a_dt = cfg.acceleration_limit * dt * _SAFETY
        if np.any(np.abs(qd_c - self.qd) > a_dt):
            return [], 'acceleration'
        n = int(math.ceil(float(np.max(np.abs(qd_c) / a_dt)) - 1e-12)) if np.any(qd_c) else 0
        plan = []
        q = q_c
        for k in range(1, n + 1):
            q = q + qd_c * (1.0 - k / n) * dt
            plan.append(q)
        seq = np.array([self.q, q_c] + plan)
        if plan and (np.any(seq[2:] < m.lower) or np.any(seq[2:] > m.upper)):
            return [], JOINT_LIMITS
        tips = tip_positions(m, seq)
        steps = np.linalg.norm(np.diff(tips, axis=0), axis=1)
        if np.any(steps > cfg.max_tip_speed * dt * _SAFETY):
            return [], 'tip_speed'
        if line is not None and plan and (np.any(line.distance(tips[2:]) > PLAN_TOLERANCE)
                                          or float(steps[1:].sum()) > STOP_DISTANCE):
            return [], 'line'
        if self.world.obstacles:
            # q_c keeps a look-ahead on top of the margin: two cycles of its link motion plus
            # its braking distance at the tip acceleration (a robot extrapolating a setpoint's
            # velocity while the next one is late must not eat into the margin)
            move = self.world.displacement_bound(q_c - self.q)
            ahead = 2.0 * move + (move / dt) ** 2 / (2.0 * cfg.tip_acceleration)
            c = self.world.clearance(seq, cap=cfg.margin + ahead + 1e-3).distance
            need = np.full(len(seq) - 1, cfg.margin)
            if c[1] < c[0]:
                need[0] += ahead                 # only while closing in: moving away is free
            if np.any(c[1:] < need):
                return [], CLEARANCE
        return plan, None

    # --- progress and status ------------------------------------------------------------------

    def _progress(self, t_ns, tip, new_tip, u_w, speed_w, dist, key) -> None:
        if key is None or speed_w == 0.0:
            self._window.clear()
            return
        if math.isfinite(dist):
            braking = _braking_speed(self.config.tip_acceleration, self.dt, dist)
            wanted = min(speed_w, braking) * self.dt
            left = float(np.linalg.norm(self._goal - new_tip)) if self._goal is not None else dist
            actual = dist - left
        else:
            wanted = speed_w * self.dt
            actual = float((new_tip - tip) @ u_w)
        self._window.append((t_ns, wanted, actual))
        while self._window and (t_ns - self._window[0][0]) * 1e-9 > STALL_WINDOW + 1e-9:
            self._window.popleft()

    def stalled(self) -> bool:
        """Tell whether the tip made < STALL_RATIO of the commanded progress (STALL_WINDOW)."""
        w = self._window
        if len(w) < 2 or (w[-1][0] - w[0][0]) * 1e-9 < STALL_WINDOW - 1.5 * self.dt:
            return False
        wanted = sum(x[1] for x in w)
        return wanted > 0.0 and sum(x[2] for x in w) < STALL_RATIO * wanted

    def _status(self, reason: str | None, key, at_rest: bool) -> str:
        if reason in _SLOW_KINDS:
            reason = None                        # slowed to the limits: judged by progress below
        if self._joint is not None:
            return reason or JOINT_SPACE
        if key is None:
            return self._event or reason or OK
        if reason is None and self.stalled():
            reason = SINGULAR if self._near_singular() else STALLED
        if reason is not None and self._mode in ('target', 'master') and self._goal is not None:
            self._want_joint = True              # the line is blocked: joint space, from rest
        if self._want_joint and at_rest:
            self._want_joint = False
            if self._replan_line(key):
                return reason or OK
            self._start_joint_motion()
            if self._joint is not None:
                return JOINT_SPACE
            if self._goal is None:
                return self._event or reason or STALLED
        return reason or self._goal_note or OK

    def _prepare_line(self, t_ns: int) -> None:
        """
        Make a target's line (and guide) before its grid starts.

        From rest towards a target: its line (and guide, where one is needed) now, before
        the grid starts, so no cycle waits for the planning.
        """
        if self._mode != 'target':
            return
        tip = self._current_tip()
        u, speed, dist, key = self._wanted(t_ns, tip)
        if key is None or speed == 0.0 or not math.isfinite(dist):
            return
        self._line, self._line_key = _Line(tip, u, 0.0), key
        self._guide = self._plan_guide(tip, u, dist, key)

    def _plan_guide(self, anchor: np.ndarray, u: np.ndarray, dist: float, key) -> Guide | None:
        """
        Plan a clearance-keeping guide for a line to the goal, where one is needed.

        A clearance-keeping guide for a line to the goal, where the least-joint-time chain
        along it would not keep the margin (None: not needed, or none found).
        """
        if nearest_chain_clear(self.model, self.world, self.q, anchor, u, 0.0, dist, self._w):
            return None
        return plan_line_guide(self.model, self.world, self.q, anchor, u, 0.0, dist, self._w,
                               key, self.config.max_tip_speed)

    def _replan_line(self, key) -> bool:
        """
        Re-plan a blocked line to a target once, from rest.

        At rest with the line to a target blocked: once per goal, a fresh line from here
        with a clearance-keeping guide through the IK family (True if one was found).
        """
        if self._mode != 'target' or self._goal is None or not self.world.obstacles \
                or self._planned_for == self._goal_version:
            return False
        self._planned_for = self._goal_version
        tip = self._current_tip()
        dist = float(np.linalg.norm(self._goal - tip))
        if dist <= self.config.target_tolerance:
            return False
        u = (self._goal - tip) / dist
        guide = plan_line_guide(self.model, self.world, self.q, tip, u, 0.0, dist, self._w, key,
                                self.config.max_tip_speed)
        if guide is None:
            return False
        self._line, self._line_key, self._guide = _Line(tip, u, 0.0), key, guide
        self._window.clear()
        return True

    def _near_singular(self) -> bool:
        """Tell whether the tip Jacobian (joint-time weighted) is near singular."""
        J = tip_jacobian(self.model, self.q)[1] * self.config.velocity_limit
        return float(np.linalg.svd(J, compute_uv=False)[-1]) < 0.02

    def _start_joint_motion(self) -> None:
        """
        Start a joint-space motion to the goal's closest IK family member.

        From rest, a joint-space line to the goal's family member closest to q (keeping the
        clearance margin when there are obstacles).
        """
        if self._plan or np.any(self.qd) or self._goal is None:
            return
        score = None
        if self.world.obstacles:
            margin = self.config.margin
            world = self.world

            def clear_score(Q):
                c = world.clearance(Q, cap=margin + 1e-3).distance
                return np.where(c >= margin, 0.0, np.inf)
            score = clear_score
        try:
            q_g = solve(self.model, self._goal, seed=self.q, score=score).q
        except UnreachableError as e:
            self._give_up(CLEARANCE if score is not None else (
                WORKSPACE if e.reason in ('out_of_reach', 'inside_core') else JOINT_LIMITS))
            return
        if np.allclose(q_g, self.q, rtol=0.0, atol=1e-12):
            return
        self._joint = _JointLine(self.q, q_g, self.config)
        self._line = None
        self._window.clear()
