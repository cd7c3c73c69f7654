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
   the nearest reachable point (status `unreachable`). With the setpoint inside the margin
   of some obstacles (a set that came onto the links) the checks keep a floor for those
   instead, the clearance the links were found at less FLOOR_DIP, and the margin from the
   others; a goal's joint motion first escapes (teleop_escape.py), then goes on as from any
   rest.
6. Status: the reason of the cycle; whenever the tip makes less than a tenth of the
   commanded progress over 0.2 s it is `singular` or `stalled` (or the blocking reason),
   never `ok`.

Modules: this one is the state machine (modes, the grid, the line and joint cycles, status);
teleop_config.py the configuration, the cycle's output and the reasons; teleop_motions.py the
tip line, the joint line and the speed search; teleop_checks.py the candidate checks
(teleop_kernels.py compiled, numpy the reference: TeleopCore(compiled=False));
teleop_guide.py the redundancy guides; teleop_master.py the master input.
"""
from __future__ import annotations

from collections import deque
import math
from typing import Sequence

import numpy as np
from snake_description.model import RobotModel
from snake_kinematics import solve, UnreachableError

from .collision import CollisionWorld
from .obstacles import Obstacle
from .planning import plan, PlannerOptions, PlanningError
from .teleop_checks import Checker, FLOOR_SLACK, SAFETY
from .teleop_config import (CLEARANCE, CLUTCH, GIVE_UP, IDLE, JOINT_LIMITS, JOINT_SPACE,
                            MEMBER_CHANGE, OK, PLANNING, REASONS, SINGULAR, STALE, STALLED,
                            TeleopConfig, TeleopStep, TIMEOUT, UNREACHABLE, WORKSPACE)
from .teleop_escape import escape_path, FLOOR_DIP, obstacles_outside
from .teleop_guide import Guide, nearest_chain_clear, plan_line_guide, transition_guide
from .teleop_master import MasterInput
from .teleop_motions import braking_speed, JointLine, Line, LineSearch, norm
from .teleop_progress import ProgressWindow, STALL_RATIO, STALL_WINDOW
from .tip_kinematics import tip_jacobian, tip_positions

__all__ = ['CLEARANCE', 'CLUTCH', 'GIVE_UP', 'IDLE', 'JOINT_LIMITS', 'JOINT_SPACE',
           'MEMBER_CHANGE', 'OK', 'PLANNING', 'REASONS', 'SINGULAR', 'STALE', 'STALL_RATIO',
           'STALL_WINDOW', 'STALLED', 'TeleopConfig', 'TeleopCore', 'TeleopStep', 'TIMEOUT',
           'tip_positions', 'UNREACHABLE', 'WORKSPACE']

_GROWTH = (4.0, 2.0, 1.4, 1.15, 1.0)   # tried relative to the last speed, when below nominal
_FRACTIONS = (1.0, 0.85, 0.6, 0.4, 0.25, 0.12, 0.05, 0.02, 1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5,
              1e-5)
_MAX_CATCH_UP = 500        # grid cycles caught up while moving (a longer stall skips ahead);
#                            at rest a late call skips ahead at once (no burst of setpoints)
_RESYNC_TIME = 5e-3        # s: see set_joint_state
_TRAIL = 200               # setpoints (2 s at 100 Hz) a settling robot may still be behind on
_ALONG = np.linspace(0.0, 1.0, 64)[:, None]   # where a straight joint line's clearance is checked
_KINK = 0.5                # a direction change re-anchors while moving if dv <= this * a dt
_HISTORY, _EVERY = 100, 5  # setpoints kept for an escape (teleop_escape): 5 s at 100 Hz
_SLOW_KINDS = ('velocity', 'acceleration', 'tip_speed', 'line')   # checks that only slow a step


class TeleopCore:
    """
    The teleoperation state machine of one robot (see the module docstring).

    compiled: the candidate checks and per-cycle kinematics by teleop_kernels.py (True, the
    default) or by the numpy reference with CollisionWorld(compiled=False) (False; the same
    setpoints: bit for bit where measured, test_teleop_compiled.py requires 1e-12).
    """

    def __init__(self, model: RobotModel, config: TeleopConfig, compiled: bool = True):
        self.model, self.config, self.compiled = model, config, bool(compiled)
        self.world = CollisionWorld(model, (), margin=config.margin, compiled=self.compiled)
        self.period_ns = int(round(1e9 / config.rate_hz))
        self.dt = self.period_ns * 1e-9
        self.checker = Checker(model, config, self.world, self.dt, compiled=self.compiled)
        self.search = LineSearch(model, self.checker)
        self.master = MasterInput(config.motion_scale, config.tremor_cutoff_hz)
        self.q: np.ndarray | None = None      # last setpoint (None until a joint state)
        self.qd: np.ndarray | None = None
        self.reason = IDLE
        self._t: int | None = None            # grid time of self.q (None while idle)
        self._plan = np.empty((0, model.n_joints))   # verified braking sequence after self.q
        self._mode: str | None = None         # 'velocity', 'target', 'master' or None
        self._cmd_v, self._cmd_t = np.zeros(3), None
        self._goal: np.ndarray | None = None
        self._goal_version = self._checked_version = 0
        self._goal_note: str | None = None    # UNREACHABLE while heading for a nearest point
        self._line: Line | None = None
        self._line_key = None                 # what the line was made for (goal or direction)
        self._joint: JointLine | None = None
        self._joint_path: list[np.ndarray] = []   # waypoints after the joint line's goal
        self._event: str | None = None        # TIMEOUT / CLUTCH / a give-up reason, until idle
        self._window = ProgressWindow()       # commanded and actual progress per cycle
        self._want_joint = False              # brake to rest, then move in joint space
        self._w = np.asarray(config.velocity_limit, float) ** 2
        self._blocked_at, self._blocked_kind = None, None   # a static blocked state and its reason
        self._guide: Guide | None = None      # the seed path the line runs through, if any
        self._gave_up: str | None = None      # why the last goal was given up, until a command
        self._planned_for = None              # the goal version a blocked line was planned for
        self._deepest: float | None = None    # clearance found inside the margin (m), else None
        self._others: CollisionWorld | None = None   # the obstacles kept at the margin then
        self._escaping = False                # a joint path out of the margin is running
        # setpoints to come not checked against this obstacle set (the pose from a joint
        # state, a braking sequence verified against the last set): their clearance is
        # looked at (_update_floor); every other setpoint was checked against the set
        self._unverified = 1
        self._history: deque = deque(maxlen=_HISTORY)   # recent setpoints, every _EVERY-th
        self._trail: deque = deque(maxlen=_TRAIL)   # every setpoint since the robot last settled
        self._emitted = 0
        self._emitted_reason = PLANNING   # the last setpoint's (repeated where the grid restarts)

    # --- inputs ------------------------------------------------------------------------------

    def set_joint_state(self, q: np.ndarray) -> None:
        """
        Measured joints.

        The first one is the setpoint. Later, while idle, one replaces it only if the robot
        was moved: farther than a joint covers in `_RESYNC_TIME` at full speed from the
        setpoint and from the path of the setpoints sent since the robot last settled on one
        (`_moved_off`). robot_node plays the stream back 0.1 s late, so at a motion's end the
        robot is still on its way along that path: taking such a state made the setpoint
        short of where the robot then came to rest, and the next motion's first step moved
        the robot's tip 0.9 mm in 10 ms (4.5 times the cap). A holding error or sensor noise
        within the tolerance never replaces it either (no hunting).
        """
        q = np.clip(np.asarray(q, float), self.model.lower, self.model.upper)
        tol = self.config.velocity_limit * _RESYNC_TIME
        if self.q is not None and not np.any(np.abs(q - self.q) > tol):
            if self.idle:
                self._trail.clear()         # settled on the setpoint: its path is done
            return
        if self.q is None or (self.idle and self._moved_off(q, tol)):
            self.q, self.qd = q, np.zeros(self.model.n_joints)
            self._plan = self._plan[:0]
            self._trail.clear()
            self._clear_floor()             # a floor of the old pose is void at the new one

    def _moved_off(self, q: np.ndarray, tol: np.ndarray) -> bool:
        """Tell whether q is farther than tol (per joint) from the path of the trail."""
        if len(self._trail) < 2:
            return True
        P = np.array(self._trail) / tol     # joints in units of the tolerance
        x = q / tol
        A, AB = P[:-1], np.diff(P, axis=0)
        L = np.einsum('ij,ij->i', AB, AB)
        t = np.clip(np.einsum('ij,ij->i', x - A, AB) / np.where(L > 0.0, L, 1.0), 0.0, 1.0)
        return bool(np.min(np.max(np.abs(A + t[:, None] * AB - x), axis=1)) > 1.0)

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """Set the obstacles to keep `margin` from (replaces the previous set)."""
        self.world = CollisionWorld(self.model, obstacles, margin=self.config.margin,
                                    compiled=self.compiled)
        self.checker.set_world(self.world)
        self._clear_floor()

    def _clear_floor(self) -> None:
        """
        Drop the floor (the margin again) and look at the clearance of q and its plan.

        After a new obstacle set, a resync to a measured pose, or the links back out of the
        margin: q and its braking sequence were not checked against the margin of this set
        (_update_floor looks at them), and a state remembered as blocked is void.
        """
        self._deepest = self._others = None
        self._escaping = False
        self._blocked_at = None
        self._unverified = len(self._plan) + 1
        self.checker.set_floor(None)

    def command_velocity(self, v: np.ndarray, t_ns: int) -> None:
        """
        Command a tip velocity.

        Tip velocity (3,) m/s in base_link, valid for `command_timeout` s; replaces a
        target or master goal.
        """
        v = np.asarray(v, float)
        with np.errstate(over='ignore'):
            speed = norm(v)
        if math.isinf(speed) and not np.any(np.isnan(v)):
            # too large to square (1e160 m/s; an infinite part from a speed scale): its
            # direction, which the cap then scales
            big = np.max(np.abs(v))
            v = np.where(np.isinf(v), np.sign(v), 0.0) if math.isinf(big) else v / big
            speed = norm(v)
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

    def halt(self, event: str) -> None:
        """
        Stop what is commanded: the tip brakes to rest within the limits.

        `event` (a status reason, e.g. 'stale_joint_states') is each braking step's reason
        until the core is idle; the next command starts anew.
        """
        self._cmd_t, self._cmd_v = None, np.zeros(3)
        self._drop_goal(event)
        if self._mode == 'master':
            self.master.release_offset()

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
        return self.checker.tip(self.q)

    def _set_goal(self, p: np.ndarray) -> None:
        if self._goal is None or (p != self._goal).any():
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
        return not len(self._plan) and (self.qd is None or not self.qd.any())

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
        moving = len(self._plan) > 0 or bool(self.qd.any()) or self._joint is not None
        if not moving and t_ns - self._t > 2 * self.period_ns:
            # at rest (e.g. after planning a guide, or a late tick after the start setpoint): a
            # gap in the stamps moves nothing. The grid restarts one period before t_ns with the
            # rest setpoint repeated there, so that the first step from rest follows a setpoint
            # one period earlier, as the acceleration limit assumes: after the older stamp
            # directly, a robot playing the stream by its stamps would accelerate 1.5-1.7x
            # over the limit
            self._t = int(t_ns) - self.period_ns
            out.append(self._emit(self.q, self.q, self._emitted_reason))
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
            return fresh and bool(self._cmd_v.any())
        if self._mode in ('target', 'master') and self._goal is not None:
            dist = norm(self._goal - self._current_tip())
            return dist > self.config.target_tolerance
        return False

    def _emit(self, q_prev: np.ndarray, q: np.ndarray, reason: str) -> TeleopStep:
        c = self.checker.clearance(q)
        v = self.checker.tip_velocity(q_prev, q)
        if self._emitted % _EVERY == 0:
            self._history.append(q)     # never changed in place (a new array each cycle)
        self._trail.append(q)
        self._emitted += 1
        self._emitted_reason = reason
        return TeleopStep(self._t, q.copy(), self.qd.copy(), v, reason, c)

    # --- one cycle -------------------------------------------------------------------------------

    def _wanted(self, t_ns: int, tip: np.ndarray):
        """Return (unit direction, wanted speed m/s, distance to go m or inf, line key)."""
        cfg = self.config
        if self._mode == 'velocity':
            if self._cmd_t is not None and (t_ns - self._cmd_t) * 1e-9 > cfg.command_timeout:
                self._cmd_t, self._cmd_v, self._event = None, np.zeros(3), TIMEOUT
            speed = norm(self._cmd_v)
            u = self._cmd_v / speed if speed > 0.0 else np.zeros(3)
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
        dist = norm(off)
        if dist <= cfg.target_tolerance:
            return np.zeros(3), 0.0, 0.0, ('g', self._goal_version)
        return off / dist, cfg.max_tip_speed, dist, ('g', self._goal_version)

    def _cycle(self, t_ns: int) -> TeleopStep:
        cfg, dt = self.config, self.dt
        if self.world.obstacles and (self._unverified or self._deepest is not None):
            self._update_floor()
        self._unverified = max(0, self._unverified - 1)
        tip = self._current_tip()
        u_w, speed_w, dist, key = self._wanted(t_ns, tip)
        at_rest = not len(self._plan) and not self.qd.any()
        if self._joint is not None:
            q_new, reason = self._joint_cycle()
        else:
            line = self._line
            if key is None or speed_w == 0.0 or self._want_joint:
                target_speed = 0.0
            elif line is None or self._line_key != key:
                kink = 0.0 if line is None else line.speed * norm(u_w - line.u)
                if at_rest or line is None or kink <= _KINK * cfg.tip_acceleration * dt:
                    speed = 0.0 if line is None or at_rest else line.speed
                    self._line = line = Line(tip, u_w, speed)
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
                target_speed = min(target_speed, braking_speed(cfg.tip_acceleration, dt, along))
            q_new, reason = self._line_cycle(target_speed, on_line and math.isfinite(dist),
                                             at_rest)
        q_prev = self.q
        self.qd = (q_new - q_prev) / dt
        self.q = q_new
        self._t = t_ns
        self._progress(t_ns, tip, self._current_tip(), u_w, speed_w, dist, key)
        at_rest = not len(self._plan) and not self.qd.any()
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

    def _update_floor(self) -> None:
        """
        Set the clearance the checks keep this cycle (Checker.set_floor).

        The margin; with the last setpoint inside it (more than FLOOR_SLACK below: an obstacle
        set that came onto the links) a floor for the obstacles it is inside the margin of:
        the clearance the links were found at less FLOOR_DIP, so they go no deeper; the others
        keep the margin. Checked setpoints keep the floor; only a braking sequence verified
        against the old set can take the links below it, and lowers it to where they are.
        During an escape (teleop_escape) the floor stays until its joint path ends.
        """
        margin = self.config.margin
        c = self.checker.clearance(self.q)
        if self._joint is None:
            self._escaping = False
        if c >= margin - FLOOR_SLACK and not self._escaping:
            if self._deepest is not None:
                self._clear_floor()
            return
        if self._deepest is None or c < self._deepest - FLOOR_DIP:
            # found inside (or taken deeper by the old set's braking): which obstacles keep
            # the whole margin is decided anew at this pose
            self._others = obstacles_outside(self.model, self.world, self.q, margin)
            self._deepest = min(c, margin)
            self._blocked_at = None
            self.checker.set_floor(self._deepest - FLOOR_DIP, self._others)

    def _line_cycle(self, target_speed: float, to_goal: bool,
                    at_rest: bool) -> tuple[np.ndarray, str | None]:
        """Make the setpoint of a cycle on the line (the module docstring, steps 2-4)."""
        cfg, dt, line = self.config, self.dt, self._line
        if line is None:
            return self._fallback(None)
        a_dt = cfg.tip_acceleration * dt
        top = cfg.max_tip_speed * SAFETY ** 2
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
        # the line itself, not its id(): a new line can take a freed one's address, and its
        # first cycle then took the old line's answer (seen: a new direction at rest stayed
        # 'workspace_boundary', the tip held, whenever CPython reused the memory)
        static = (line, line.s, nominal, to_goal, self.q.tobytes()) if at_rest else None
        blocked = self._blocked_at
        if static is not None and blocked is not None and blocked[0] is line \
                and static[1:] == blocked[1:]:
            return self._fallback(self._blocked_kind)   # the same state as last cycle: same answer
        best, failure = self.search.search(speeds, self.q, self.qd, line, self._goal, to_goal,
                                           self._guide, self._line_key)
        if best is None and static is not None and self._guide is None \
                and failure not in (WORKSPACE, CLEARANCE):
            # the member of the setpoint ends here (a joint limit): change member on the line
            self._guide = transition_guide(self.model, self.world, self.q, line.anchor, line.u,
                                           line.s, self._w, self._line_key)
            if self._guide is not None:
                best, failure = self.search.search(speeds, self.q, self.qd, line, self._goal,
                                                   to_goal, self._guide, self._line_key)
        if best is None:
            self._blocked_at, self._blocked_kind = static, failure
            return self._fallback(failure)
        self._plan = best.plan
        line.s, line.speed = line.parameter(best.point), 0.0 if best.landed else best.speed
        guide = self._guide
        if guide is not None and line.s >= guide.s1 - 1e-12:
            self._guide = None                  # the guide's end: the line goes on from here
        if guide is not None and guide.kind == 'transition':
            return best.q, MEMBER_CHANGE
        # slowed by a boundary, a limit or an obstacle ahead: that is the reason
        return best.q, failure if failure in (WORKSPACE, JOINT_LIMITS, CLEARANCE) else None

    def _fallback(self, failure: str | None) -> tuple[np.ndarray, str | None]:
        """Follow the verified braking sequence (or hold at rest)."""
        if len(self._plan):
            q_new, self._plan = self._plan[0].copy(), self._plan[1:]
        else:
            q_new = self.q.copy()
        if self._line is not None:
            s_new = self._line.parameter(self.checker.tips(q_new)[0])
            self._line.speed = (s_new - self._line.s) / self.dt if len(self._plan) else 0.0
            self._line.s = s_new
        return q_new, failure

    def _joint_cycle(self) -> tuple[np.ndarray, str | None]:
        dt, jl = self.dt, self._joint
        remaining = 1.0 - jl.lam
        # the braking curve uses 60 % of the deceleration: the discrete landing step may need more
        braking = braking_speed(0.6 * jl.a_max, dt, remaining)
        nominal = min(jl.speed + jl.a_max * dt, jl.v_max, braking)
        if jl.stop:
            if jl.speed <= 0.0 and not len(self._plan):
                self._joint = self._line = None
                self._joint_path = []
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
            plan, kind = self.checker.verify(q_c, self.q, self.qd, None)
            if kind is None:
                self._plan = plan
                jl.speed, jl.lam = (l_new - jl.lam) / dt, l_new
                if l_new >= 1.0 and not len(plan) and self._joint_path and not jl.stop:
                    # at rest at a waypoint of the planned path: on to the next, from rest
                    self._joint = JointLine(q_c, self._joint_path.pop(0), self.config)
                elif l_new >= 1.0 and not len(plan):
                    self._joint = self._line = None      # arrived: the line takes the rest
                    self._window.clear()
                return q_c, JOINT_SPACE
            failure = kind
        q_new, _ = self._fallback(None)
        dd = float(jl.delta @ jl.delta)
        if dd > 0.0:
            l_new = float((q_new - jl.start) @ jl.delta) / dd
            jl.speed, jl.lam = (l_new - jl.lam) / dt, l_new
        if not len(self._plan) and np.allclose(q_new, self.q, rtol=0.0, atol=0.0):
            self._joint = self._line = None
            self._joint_path = []
            if self._goal is not None and not self._escaping and self._deepest is not None:
                # stuck at rest inside the margin of a set that came during the joint motion:
                # the line's way from rest (re-plan, else escape) instead of giving up
                self._want_joint = True
                return q_new, failure
            # stuck at rest: the goal is given up with the reason
            self._give_up(failure if failure in (CLEARANCE, JOINT_LIMITS) else STALLED)
        return q_new, failure

    # --- progress and status ------------------------------------------------------------------

    def _progress(self, t_ns, tip, new_tip, u_w, speed_w, dist, key) -> None:
        if key is None or speed_w == 0.0:
            self._window.clear()
            return
        if math.isfinite(dist):
            braking = braking_speed(self.config.tip_acceleration, self.dt, dist)
            wanted = min(speed_w, braking) * self.dt
            left = norm(self._goal - new_tip) if self._goal is not None else dist
            actual = dist - left
        else:
            wanted = speed_w * self.dt
            actual = float((new_tip - tip) @ u_w)
        self._window.add(t_ns, wanted, actual)

    def stalled(self) -> bool:
        """Tell whether the tip made < STALL_RATIO of the commanded progress (STALL_WINDOW)."""
        return self._window.stalled(self.dt)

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
        self._line, self._line_key = Line(tip, u, 0.0), key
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
        dist = norm(self._goal - tip)
        if dist <= self.config.target_tolerance:
            return False
        u = (self._goal - tip) / dist
        guide = plan_line_guide(self.model, self.world, self.q, tip, u, 0.0, dist, self._w, key,
                                self.config.max_tip_speed)
        if guide is None:
            return False
        self._line, self._line_key, self._guide = Line(tip, u, 0.0), key, guide
        self._window.clear()
        return True

    def _near_singular(self) -> bool:
        """Tell whether the tip Jacobian (joint-time weighted) is near singular."""
        J = tip_jacobian(self.model, self.q)[1] * self.config.velocity_limit
        return float(np.linalg.svd(J, compute_uv=False)[-1]) < 0.02

    def _planned_path(self) -> list[np.ndarray] | None:
        """
        Joint waypoints (after q) to the goal from planner_node's planner, or None.

        planning.plan through the goal from q with the obstacles: straight joint lines between
        its waypoints keep the margin (the planner's own check); the cycle's checks still
        verify every setpoint. None when it finds no plan (e.g. q already inside the margin).
        """
        try:
            result = plan(self.world, self.q, self._goal[None], PlannerOptions())
        except PlanningError:
            return None
        return [np.array(w, float) for w in result.waypoints[1:]]

    def _start_joint_motion(self) -> None:
        """
        Start a joint-space motion to the goal's closest IK family member.

        From rest, a joint-space line to the goal's family member closest to q (keeping the
        clearance margin when there are obstacles). Where that straight line would break the
        margin, the waypoints of planner_node's planner instead (_planned_path), one joint line
        after another, each from rest (an obstacle set that came while a target motion ran:
        the one re-plan of the line at rest had failed and the straight line was blocked).
        With q inside the margin (the set came onto the links) the way out of it instead
        (teleop_escape.escape_path: never deeper than the links were); from its end the line
        takes the goal up again as from any rest (a re-plan allowed again). No way out gives
        the goal up ('clearance').
        """
        if len(self._plan) or self.qd.any() or self._goal is None:
            return
        score = None
        if self.world.obstacles:
            margin = self.config.margin
            world = self.world
            c = self.checker.clearance(self.q)
            if c < margin - FLOOR_SLACK:
                self._update_floor()
                floor = min(self._deepest, c)
                path = escape_path(self.model, world, self.q, self.config.velocity_limit,
                                   margin, floor, self._history, self._others)
                if not path:
                    self._give_up(CLEARANCE)
                    return
                self._planned_for = None
                self._start_joint_path(path)
                self._escaping = True
                return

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
        path = [q_g]
        if score is not None and np.any(score(self.q + _ALONG * (q_g - self.q))):
            path = self._planned_path() or path   # the straight line breaks the margin
        self._start_joint_path(path)

    def _start_joint_path(self, path: list[np.ndarray]) -> None:
        """Move through the joint waypoints `path` from rest, one straight line after another."""
        self._joint = JointLine(self.q, path[0], self.config)
        self._joint_path = list(path[1:])
        self._line = None
        self._window.clear()
