"""
The simulated robot behind robot_node, in two modes, stepped once per published state.

kinematic: the joints follow the setpoint through `LimitedTracker` (never outside the
    position, velocity and acceleration limits); the effort is the inverse dynamics of
    that motion.
dynamic: the same tracker, run at the physics rate, gives a reference (q_d, qd_d, qdd_d);
    a computed-torque controller tau = M(q) (qdd_d + kp e + kd e_dot) + h(q, qd) drives the
    plant, integrated by forward dynamics (ABA, semi-implicit Euler) in `plant_substeps`
    sub-steps per control step with the torque held (a digital controller's zero-order hold).
    The plant meets hard stops at the position limits (velocity into a stop is removed).
Joint vectors follow the model's joint order, SI units; effort in N (insertion) and N*m.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .dynamics import Dynamics
from .tracker import LimitedTracker

KINEMATIC = 'kinematic'
DYNAMIC = 'dynamic'
MODES = (KINEMATIC, DYNAMIC)


class RobotState(NamedTuple):
    """The robot after a step: position, velocity, acceleration and joint effort (n,)."""

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    effort: np.ndarray


class SimulatedRobot:
    """
    One robot stepped every `period` s toward the latest setpoint.

    dynamics: the Dynamics of the robot (limits come from its RobotModel unless
    velocity_limit / acceleration_limit override them); mode: 'kinematic' or 'dynamic';
    physics_rate (Hz): minimum control/integration rate in dynamic mode; kp (1/s^2),
    kd (1/s): computed-torque gains; plant_substeps: ABA sub-steps per control step.
    """

    def __init__(self, dynamics: Dynamics, mode: str, period: float, q0, velocity_limit=None,
                 acceleration_limit=None, physics_rate: float = 1000.0, kp: float = 900.0,
                 kd: float = 60.0, plant_substeps: int = 4):
        if mode not in MODES:
            raise ValueError(f'mode must be one of {MODES}, got {mode!r}')
        if not period > 0:
            raise ValueError('period must be positive')
        robot = dynamics.robot
        self.dynamics, self.mode, self.period = dynamics, mode, float(period)
        self.lower, self.upper = robot.lower, robot.upper
        self.velocity_limit = np.asarray(robot.velocity_limit if velocity_limit is None
                                         else velocity_limit, float)
        self.acceleration_limit = np.asarray(
            robot.acceleration_limit if acceleration_limit is None else acceleration_limit, float)
        self.steps = 1 if mode == KINEMATIC else max(1,
                                                     math.ceil(physics_rate * self.period - 1e-9))
        self.dt = self.period / self.steps
        self.kp, self.kd, self.plant_substeps = float(kp), float(kd), int(plant_substeps)
        if mode == DYNAMIC and not (self.kp > 0 and self.kd > 0 and self.plant_substeps >= 1):
            raise ValueError('dynamic mode needs kp > 0, kd > 0 and plant_substeps >= 1')
        self.tracker = LimitedTracker(self.lower, self.upper, self.velocity_limit,
                                      self.acceleration_limit, self.dt, q0)
        self.q, self.v = self.tracker.q.copy(), np.zeros(robot.n_joints)
        self.effort = dynamics.gravity(self.q)

    @property
    def physics_rate(self) -> float:
        """Rate (Hz) of the tracker (kinematic) or of the control loop (dynamic)."""
        return 1.0 / self.dt

    def step(self, target, target_velocity=None) -> RobotState:
        """
        Advance one period toward the setpoint; returns the state at the period's end.

        target: the setpoint position at the start of the period; with target_velocity the
        setpoint moves on at that velocity during the period (it is also fed forward).
        """
        if self.mode == KINEMATIC:
            ref = self.tracker.step(target, target_velocity)
            self.q, self.v = ref.q, ref.v
            self.effort = self.dynamics.rnea(ref.q, ref.v, ref.a)
            return RobotState(ref.q, ref.v, ref.a, self.effort)
        v_start = self.v
        target = np.asarray(target, dtype=float)
        for i in range(self.steps):
            moving = (target if target_velocity is None
                      else target + target_velocity * (i * self.dt))
            ref = self.tracker.step(moving, target_velocity)
            command = ref.a + self.kp * (ref.q - self.q) + self.kd * (ref.v - self.v)
            self.effort = self.dynamics.rnea(self.q, self.v, command)
            self._integrate(self.effort)
        return RobotState(self.q.copy(), self.v.copy(), (self.v - v_start) / self.period,
                          self.effort.copy())

    def _integrate(self, tau) -> None:
        h = self.dt / self.plant_substeps
        q, v = self.q, self.v
        for _ in range(self.plant_substeps):
            v = v + h * self.dynamics.aba(q, v, tau)
            q = q + h * v
            low, high = q < self.lower, q > self.upper
            if low.any() or high.any():  # hard stop
                q = np.clip(q, self.lower, self.upper)
                v = np.where((low & (v < 0)) | (high & (v > 0)), 0.0, v)
        self.q, self.v = q, v
