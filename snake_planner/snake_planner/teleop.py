"""Teleoperation core (no rclpy, no messages): turns operator tip commands into joint
setpoints, one `step(t_ns)` per control cycle, MoveIt-Servo style.

Inputs (all base_link, SI):
- `command_velocity(v, t_ns)`: tip linear velocity (m/s), valid for `command_timeout` s;
- `command_target(p, t_ns)`: an absolute tip goal (m), approached at up to `max_tip_speed`
  (given up when blocking leaves less than a tenth of that speed, e.g. a goal out of reach);
- `set_joint_state(q)`: the measured joints (used while idle, to start from the real pose);
- `set_obstacles(obstacles)`: the obstacle set clearance is kept from.

Each step:
1. the wanted tip velocity (zero once a velocity command is older than the timeout) is
   reached through a tip acceleration limit, so starts and stops are smooth;
2. the next tip point p + v dt is solved inside the IK redundancy family from the current
   setpoint (continuity first: the member closest to it in joint time; then clearance: if
   that member is closer than the margin to an obstacle, the closest member that keeps it);
3. if the point is out of the workspace, only reachable against a joint limit, or closer
   than the margin (plus the braking distance and two cycles of travel), the velocity component into the blocking
   direction (the outward normal of the reachable set, or minus the clearance gradient)
   is removed and the tip slides along, or stops; motion away is always allowed. The
   reason is reported;
4. the tip velocity is scaled down until every joint stays inside its velocity limit; and
   the joint setpoint change is finally clipped to the velocity and acceleration limits,
   so the command never jumps (off-family start poses are joined the same way). A motion
   starts with one setpoint at rest, and while idle the setpoint follows the measured joints
   only when the robot was moved, so the stream is continuous across pauses too.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from snake_description.kinematics import tip_position
from snake_description.model import RobotModel
from snake_kinematics.geometric import UnreachableError, solve

from .collision import CollisionWorld
from .obstacles import Obstacle

#: Reasons a step reports ('ok' while moving freely, 'idle' when at rest).
OK, IDLE, TIMEOUT, WORKSPACE, JOINT_LIMITS, CLEARANCE, JOINING = (
    'ok', 'idle', 'timeout', 'workspace_boundary', 'joint_limits', 'clearance', 'joining_family')
_MAX_DT = 0.25            # s: a late cycle integrates the elapsed time, at most this much
_FD_STEP = 1e-4           # m: finite-difference step of the clearance gradient
_REASON_HOLD = 0.2        # s: a blocking reason is still reported this long after it last applied
_GIVE_UP = 0.1            # a blocked target is dropped below this fraction of max_tip_speed
_RESYNC_TIME = 5e-3       # s: see set_joint_state
_REST_SPEED = 1e-9        # m/s, rad/s: joint speeds below this count as at rest


@dataclass(frozen=True)
class TeleopConfig:
    """rate_hz: control rate; max_tip_speed (m/s); tip_acceleration (m/s^2); command_timeout
    (s); margin: clearance to keep (m); target_tolerance: distance at which a target counts
    as reached (m); velocity_limit / acceleration_limit: per joint (model order, SI)."""

    rate_hz: float
    max_tip_speed: float
    tip_acceleration: float
    command_timeout: float
    margin: float
    target_tolerance: float
    velocity_limit: np.ndarray
    acceleration_limit: np.ndarray

    @classmethod
    def for_model(cls, model: RobotModel, **overrides) -> 'TeleopConfig':
        """Defaults: 100 Hz, 0.02 m/s, 0.5 m/s^2, 0.1 s, the model's margin and limits."""
        values = dict(rate_hz=100.0, max_tip_speed=0.02, tip_acceleration=0.5, command_timeout=0.1,
                      margin=float(model.clearance_margin), target_tolerance=1e-5,
                      velocity_limit=np.asarray(model.velocity_limit, float),
                      acceleration_limit=np.asarray(model.acceleration_limit, float))
        values.update(overrides)
        return cls(**values)


@dataclass(frozen=True)
class TeleopStep:
    """One cycle's output: joint setpoint q (model order, m/rad), its velocity qd (m/s,
    rad/s), the tip velocity actually commanded (3,) m/s, why motion was limited (`reason`,
    one of the module's reasons) and the clearance of q (m, inf without obstacles)."""

    q: np.ndarray
    qd: np.ndarray
    tip_velocity: np.ndarray
    reason: str
    clearance: float


class _Blocked(Exception):
    def __init__(self, reason: str, normal: np.ndarray):
        super().__init__(reason)
        self.reason, self.normal = reason, normal


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 0.0 else np.zeros(3)


class TeleopCore:
    """The teleoperation state machine of one robot (see the module docstring)."""

    def __init__(self, model: RobotModel, config: TeleopConfig):
        self.model, self.config = model, config
        self.world = CollisionWorld(model, (), margin=config.margin)
        self.q: np.ndarray | None = None      # joint setpoint (None until a joint state)
        self.qd = np.zeros(model.n_joints)
        self.v = np.zeros(3)                  # commanded tip velocity (m/s)
        self._cmd_v = np.zeros(3)
        self._cmd_t: int | None = None
        self._target: np.ndarray | None = None
        self._timed_out = False
        self._blocked, self._blocked_t = None, 0
        self._at_rest = True
        self._last_t: int | None = None
        self.reason = IDLE

    # --- inputs ------------------------------------------------------------------------------

    def set_joint_state(self, q: np.ndarray) -> None:
        """Measured joints. The first one is the setpoint; later, while idle, they replace it
        only if the robot was moved (by more than a joint covers in `_RESYNC_TIME` at full
        speed), so a robot still settling onto the last setpoint never makes the stream jump."""
        q = np.clip(np.asarray(q, float), self.model.lower, self.model.upper)
        if self.q is None or (self.idle and np.any(np.abs(q - self.q) > self.config.velocity_limit * _RESYNC_TIME)):
            self.q = q
            self.qd = np.zeros(self.model.n_joints)

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        self.world = CollisionWorld(self.model, obstacles, margin=self.config.margin)

    def command_velocity(self, v: np.ndarray, t_ns: int) -> None:
        """Tip velocity (3,) m/s in base_link, valid for `command_timeout` s; cancels a target."""
        v = np.asarray(v, float)
        speed = float(np.linalg.norm(v))
        if speed > self.config.max_tip_speed:
            v = v * (self.config.max_tip_speed / speed)
        self._cmd_v, self._cmd_t, self._target, self._timed_out = v, int(t_ns), None, False

    def command_target(self, p: np.ndarray, t_ns: int) -> None:
        """Absolute tip goal (3,) m in base_link; replaces any velocity command."""
        self._target, self._cmd_t, self._cmd_v = np.asarray(p, float).copy(), None, np.zeros(3)
        self._timed_out = False

    @property
    def idle(self) -> bool:
        """At rest with nothing commanded (the setpoint then follows the measured joints)."""
        return (self._target is None and self._cmd_t is None and not np.any(self.v)
                and not np.any(self.qd))

    # --- one cycle -----------------------------------------------------------------------

    def _wanted_velocity(self, t_ns: int, p: np.ndarray, dt: float) -> tuple[np.ndarray, str]:
        cfg = self.config
        if self._target is not None:
            offset = self._target - p
            dist = float(np.linalg.norm(offset))
            if dist <= cfg.target_tolerance:
                self._target = None
                return np.zeros(3), OK
            # accelerate within the limit, brake on the discrete stopping curve (the speed
            # from which steps decelerating by a*dt cover `dist`), land on the target
            a_dt = cfg.tip_acceleration * dt
            braking = a_dt * (math.sqrt(0.25 + 2.0 * dist / (a_dt * dt)) - 0.5)
            speed = min(cfg.max_tip_speed, braking, dist / dt, float(np.linalg.norm(self.v)) + a_dt)
            return offset / dist * speed, OK
        if self._cmd_t is None:
            return np.zeros(3), TIMEOUT if self._timed_out else OK
        if (t_ns - self._cmd_t) * 1e-9 > cfg.command_timeout:
            self._cmd_t, self._cmd_v, self._timed_out = None, np.zeros(3), True
            return np.zeros(3), TIMEOUT
        return self._cmd_v, OK

    def _solve(self, p: np.ndarray, dt: float, v: np.ndarray) -> tuple[np.ndarray, float]:
        """Configuration for tip p (continuity first, then clearance); raises _Blocked."""
        try:
            sol = solve(self.model, p, seed=self.q, insertion=float(self.q[0]))
        except UnreachableError as e:
            reason = WORKSPACE if e.reason in ('out_of_reach', 'inside_core') else JOINT_LIMITS
            normal = _unit(p - e.nearest_point) if e.nearest_point is not None else _unit(v)
            raise _Blocked(reason, normal if np.any(normal) else _unit(v)) from None
        if sol.method != 'geometric':
            raise _Blocked(JOINT_LIMITS, _unit(v))
        q = sol.q
        if not self.world.obstacles:
            return q, math.inf
        # look ahead by the braking distance at the tip acceleration plus two cycles of travel
        # (the robot may extrapolate a command's velocity for a cycle, and the joint limiter
        # and the robot's own tracking need about a cycle to stop)
        speed = float(np.linalg.norm(v))
        cycle = max(dt, 1.0 / self.config.rate_hz)
        need = self.config.margin + speed * speed / (2.0 * self.config.tip_acceleration) + 2.0 * speed * cycle
        c = float(self.world.clearance(q[None]).distance[0])
        if c < need:
            def score(Q):
                return np.where(self.world.clearance(Q).distance >= need, 0.0, np.inf)
            try:
                q = solve(self.model, p, seed=self.q, insertion=float(self.q[0]), score=score).q
                c = float(self.world.clearance(q[None]).distance[0])
            except UnreachableError:
                raise _Blocked(CLEARANCE, self._clearance_normal(p, v)) from None
        return q, c

    def _clearance_normal(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Minus the gradient of clearance w.r.t. the tip point (forward differences)."""
        def c_at(x):
            try:
                q = solve(self.model, x, seed=self.q, insertion=float(self.q[0])).q
            except UnreachableError:
                return -math.inf
            return float(self.world.clearance(q[None]).distance[0])
        base = c_at(p)
        g = np.array([c_at(p + _FD_STEP * e) - base for e in np.eye(3)]) / _FD_STEP
        n = -_unit(np.where(np.isfinite(g), g, 0.0))
        return n if np.any(n) else _unit(v)

    def step(self, t_ns: int) -> TeleopStep | None:
        """Advance one cycle to time t_ns; None while there is no joint state or nothing to do."""
        if self.q is None:
            return None
        cfg = self.config
        period = 1.0 / cfg.rate_hz
        dt = period if self._last_t is None else min(max((t_ns - self._last_t) * 1e-9, 0.0), _MAX_DT)
        self._last_t = t_ns
        if dt <= 0.0 or self.idle:
            self.reason, self._at_rest = IDLE, True
            return None
        if self._at_rest:
            # a motion starts with the setpoint at rest: the stream's first step then needs no
            # velocity change over the idle gap before it
            self._at_rest = False
            c = float(self.world.clearance(self.q[None]).distance[0]) if self.world.obstacles else math.inf
            return TeleopStep(self.q.copy(), self.qd.copy(), self.v.copy(), OK, c)
        p = tip_position(self.model, self.q)
        wanted, reason = self._wanted_velocity(t_ns, p, dt)
        if self._target is not None:
            v = wanted
        else:
            dv = wanted - self.v
            max_dv = cfg.tip_acceleration * dt
            if np.linalg.norm(dv) > max_dv:
                dv = dv * (max_dv / np.linalg.norm(dv))
            v = self.v + dv
        q_goal, clearance, v, blocked = self._plan(p, v, dt)
        if blocked:
            self._blocked, self._blocked_t = blocked, t_ns
            if self._target is not None and np.linalg.norm(v) < _GIVE_UP * cfg.max_tip_speed:
                self._target = None      # a target it can hardly get closer to is given up
        elif self._blocked and (t_ns - self._blocked_t) * 1e-9 < _REASON_HOLD and reason == OK:
            blocked = self._blocked      # sliding along a limit flips cycle by cycle: keep saying why
        reason = blocked or reason
        qd = (q_goal - self.q) / dt
        qd = np.clip(qd, -cfg.velocity_limit, cfg.velocity_limit)
        qd = np.clip(qd, self.qd - cfg.acceleration_limit * dt, self.qd + cfg.acceleration_limit * dt)
        q = np.clip(self.q + qd * dt, self.model.lower, self.model.upper)
        self.qd = (q - self.q) / dt
        self.q, self.v = q, v
        if not np.any(v) and np.all(np.abs(self.qd) < _REST_SPEED):
            self.qd = np.zeros(self.model.n_joints)   # settled: the next cycle may be idle
        self.reason = reason
        return TeleopStep(self.q.copy(), self.qd.copy(), v.copy(), reason, clearance)

    def _plan(self, p: np.ndarray, v: np.ndarray, dt: float):
        """(joint goal, its clearance, tip velocity kept, blocking reason or None) of a cycle."""
        cfg = self.config
        blocked = None
        for _ in range(4):
            try:
                q, c = self._solve(p + v * dt, dt, v)
            except _Blocked as b:
                blocked = b.reason
                into = float(v @ b.normal)
                # remove the component into the blocked direction; a block that motion away
                # from it does not clear means the normal is unknown: stop
                v = v - into * b.normal if into > 0.0 else np.zeros(3)
                if not np.any(v):
                    break
                continue
            ratio = float(np.max(np.abs(q - self.q) / (cfg.velocity_limit * dt)))
            if ratio <= 1.0 + 1e-9:
                return q, c, v, blocked
            if not np.any(v):
                return q, c, v, blocked or JOINING
            v = v / ratio      # slower, so every joint stays inside its velocity limit
        # stopped: hold the current tip point (on its family member; an off-family pose is joined)
        try:
            q, c = self._solve(p, dt, np.zeros(3))
        except _Blocked:
            q = self.q.copy()
            c = float(self.world.clearance(q[None]).distance[0]) if self.world.obstacles else math.inf
        if blocked is None and float(np.max(np.abs(q - self.q) / (cfg.velocity_limit * dt))) > 1.0 + 1e-9:
            blocked = JOINING
        return q, c, np.zeros(3), blocked
