"""
What the teleoperation core is configured with and what it reports (no rclpy).

TeleopConfig (rates, speeds, limits; SI), TeleopStep (one grid cycle's output: joints in model
order, m / rad; the tip in base_link, m) and the reasons a cycle reports (REASONS).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from snake_description.model import RobotModel

#: Reasons a cycle reports ('ok' while moving as commanded, 'idle' when at rest).
OK, IDLE, TIMEOUT, WORKSPACE, JOINT_LIMITS, CLEARANCE = (
    'ok', 'idle', 'timeout', 'workspace_boundary', 'joint_limits', 'clearance')
SINGULAR, STALLED, JOINT_SPACE, UNREACHABLE, CLUTCH, MEMBER_CHANGE = (
    'singular', 'stalled', 'joint_space', 'unreachable', 'clutch_released', 'member_change')
#: a command arrived: its motion starts from rest (a target's line and guide are planned)
PLANNING = 'planning'
#: /joint_states went silent (teleop_node's joint_state_timeout): the tip brakes to rest
STALE = 'stale_joint_states'
REASONS = (OK, IDLE, TIMEOUT, WORKSPACE, JOINT_LIMITS, CLEARANCE, SINGULAR, STALLED, JOINT_SPACE,
           UNREACHABLE, CLUTCH, MEMBER_CHANGE, PLANNING, STALE)
#: reasons a goal is given up with; they stay (also at rest) until the next command
GIVE_UP = (STALLED, CLEARANCE, JOINT_LIMITS, WORKSPACE, SINGULAR, 'out_of_reach', 'inside_core')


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
