"""
robot_node: the simulated robot.

Follows /snake/joint_command (sensor_msgs/JointState, positions and optional velocities, matched by
name) and publishes /joint_states (position, velocity, effort; the model's joint order) at
`publish_rate`.

Timing: every state is one fixed step of 1/publish_rate and is stamped with its instant on
the node clock's timer grid (t0 + k / publish_rate), so stamps are evenly spaced and match
the motion exactly. A tick the OS delivers late is caught up (the missed states are stepped
and published with their own stamps), up to 0.5 s; a longer stall skips ahead with a warning.

A setpoint outside the joint limits is clamped (and reported on /snake/robot/status with
level WARN, reason 'clamped_to_limits'); a bad one (NaN/inf, unknown or missing joints,
mismatched lengths) is ignored and reported with level ERROR and the bridge's reason. When
commands stop the robot settles on the last setpoint and holds it; a command's velocities
move its setpoint on (and are fed forward) for `velocity_timeout` s after it arrives.
A stream of setpoints (teleop_node, planner_node: stamped, with velocities, consistent with
them) is played back by its stamps instead, slightly delayed (playback.py), so a late or
bunched setpoint never makes the joints catch up faster than the stream moves.

Commands are taken raw (serialized) and read with snake_msgs_bridge.cdr_joint_state: the
usual setpoint (little endian, the model's joints in its order, finite values, a valid
stamp) the short way (JointStateReader.read), any other decoded and checked in full with
the same reasons as a message; bytes that hold no JointState are reported as 'bad_cdr'.
At up to 1000 setpoints a second: the parse and check took 116 us per setpoint as a Python
message, 13 us the short way (in process, load 3-7).
"""
from __future__ import annotations

import inspect

import numpy as np
from rclpy.node import Node
from rclpy.qos import QoSProfile
from snake_description.model_file import declare_model
from snake_msgs_bridge import topics
from snake_msgs_bridge.cdr_joint_state import (decode_joint_state, JointStateEncoder,
                                               JointStateReader)
from snake_msgs_bridge.diagnostics import bad_stamp_status, ERROR, make_status, WARN
from snake_msgs_bridge.errors import MessageError
from snake_msgs_bridge.joint_state import joint_state_to_arrays
from snake_msgs_bridge.parameters import at_startup, NodeParameters
from snake_msgs_bridge.spin import spin_node
from snake_msgs_bridge.stamps import time_to_ns

from .dynamics import Dynamics
from .playback import SetpointPlayback
from .simulator import KINEMATIC, MODES, SimulatedRobot

# A node stalled longer than this (ns) skips ahead on its grid instead of publishing a burst.
MAX_CATCH_UP_NS = 500_000_000


def stated(callback):
    """
    Return a function calling `callback()` that states its signature (no arguments).

    rclpy's EventsExecutor asks `inspect.signature` of a timer's callback at every tick
    whether it takes a TimerInfo: ~40 µs for a bound method on the test machine, 4 ms a
    second at 100 Hz; a function carrying `__signature__` answers at once (~3 µs).
    """
    def call():
        callback()
    call.__signature__ = inspect.Signature()
    return call


class RobotNode(Node):

    def __init__(self, **kwargs):
        super().__init__('robot_node', **kwargs)
        params = NodeParameters(self)
        declare = params.declare
        self.robot = declare_model(params)
        n = self.robot.n_joints
        joints = f'model joint order {list(self.robot.joint_names)}'
        gravity = declare(
            'gravity_world',
            self.robot.gravity_world.tolist(),
            'Gravity in the world frame (m/s^2); default from the model',
            size=3,
        )
        p = {}
        p['mode'] = declare(
            'mode',
            'kinematic',
            f'Simulation mode, one of {list(MODES)}: kinematic '
            '(limit-respecting tracking) or dynamic (computed-torque control of the forward '
            'dynamics)',
            choices=MODES,
        )
        p['publish_rate'] = declare(
            'publish_rate', 100.0, 'Rate of /joint_states (Hz)', lo=1.0, hi=2000.0
        )
        p['physics_rate'] = declare(
            'physics_rate',
            1000.0,
            'Minimum control and integration rate in ' 'dynamic mode (Hz)',
            lo=100.0,
            hi=20000.0,
        )
        p['initial_positions'] = declare(
            'initial_positions',
            [0.0] * n,
            f'Initial joint positions in {joints} ' '(m, rad), clamped into the limits',
            size=n,
        )
        p['velocity_limits'] = declare(
            'velocity_limits',
            self.robot.velocity_limit.tolist(),
            f'Velocity limit per joint in {joints} (m/s, rad/s); default from the ' 'model',
            size=n,
            lo=1e-9,
            hi=1e3,
        )
        p['acceleration_limits'] = declare(
            'acceleration_limits',
            self.robot.acceleration_limit.tolist(),
            f'Acceleration limit per joint in {joints} (m/s^2, rad/s^2); default '
            'from the model',
            size=n,
            lo=1e-9,
            hi=1e6,
        )
        p['kp'] = declare(
            'kp', 900.0, 'Dynamic mode: computed-torque position gain (1/s^2)', lo=1e-3, hi=1e7
        )
        p['kd'] = declare(
            'kd', 60.0, 'Dynamic mode: computed-torque velocity gain (1/s)', lo=1e-3, hi=1e5
        )
        p['plant_substeps'] = declare(
            'plant_substeps',
            4,
            'Dynamic mode: forward-dynamics sub-steps per ' 'control step (torque held)',
            lo=1,
            hi=100,
        )
        p['velocity_timeout'] = declare(
            'velocity_timeout',
            0.1,
            'A command velocity moves the setpoint on '
            'for this long after the command arrives (s)',
            lo=0.0,
            hi=10.0,
            apply=self._set_velocity_timeout,
        )
        self.period = 1.0 / p['publish_rate']
        dynamics = at_startup(
            'bad_parameter', 'gravity_world', Dynamics, self.robot, gravity_world=gravity
        )
        self.sim = at_startup(
            'bad_parameter',
            'robot_node',
            SimulatedRobot,
            dynamics,
            p['mode'],
            self.period,
            np.array(p['initial_positions']),
            velocity_limit=np.array(p['velocity_limits']),
            acceleration_limit=np.array(p['acceleration_limits']),
            physics_rate=p['physics_rate'],
            kp=p['kp'],
            kd=p['kd'],
            plant_substeps=p['plant_substeps'],
        )
        self._set_velocity_timeout(p['velocity_timeout'])
        self._period_ns = int(round(self.period * 1e9))
        self._next_ns = None
        self._target = self.sim.q.copy()
        self._target_velocity = None
        self._command_ns = 0
        self._playback = SetpointPlayback(self.sim.acceleration_limit, self.period)
        self._rest = None   # (setpoint, state) of a step that changed nothing (see _step)

        # /joint_states written as CDR bytes (cdr_joint_state): no Python message per state
        self._state_cdr = JointStateEncoder(self.robot.joint_names)
        self._state_pub = self.create_publisher(
            topics.JOINT_STATES.msg_class, topics.JOINT_STATES.name, topics.JOINT_STATES.qos)
        self._status_pub = self.create_publisher(
            topics.ROBOT_STATUS.msg_class, topics.ROBOT_STATUS.name, topics.ROBOT_STATUS.qos)
        # keep a burst of setpoints (a commander catching up after a stall): depth 100
        command_qos = QoSProfile(depth=100, history=topics.JOINT_COMMAND.qos.history,
                                 reliability=topics.JOINT_COMMAND.qos.reliability,
                                 durability=topics.JOINT_COMMAND.qos.durability)
        self._command_reader = JointStateReader(self.robot.joint_names)
        self.create_subscription(topics.JOINT_COMMAND.msg_class, topics.JOINT_COMMAND.name,
                                 self._on_command, command_qos, raw=True)
        self._timer = self.create_timer(self.period, stated(self._on_tick))
        self.get_logger().info(f'{p["mode"]} robot, /joint_states at {p["publish_rate"]:g} Hz, '
                               f'{"tracker" if p["mode"] == "kinematic" else "control"} at '
                               f'{self.sim.physics_rate:g} Hz')

    def _set_velocity_timeout(self, seconds: float) -> None:
        self._velocity_timeout_ns = int(seconds * 1e9)

    def _report(self, stamp_ns: int, level: int, message: str, reason: str, values=None) -> None:
        self._status_pub.publish(make_status(self.get_name(), stamp_ns, level, message, reason,
                                             values))

    def _on_command(self, raw: bytes) -> None:
        got = self._command_reader.read(raw, check_stamp=True)
        if got is None:
            got = self._checked_command(raw)
            if got is None:
                return
        self._apply(*got)

    def _checked_command(self, raw: bytes):
        """Decode and check a command the short way did not take: (stamp, q, qd) or None."""
        try:
            msg = decode_joint_state(raw)
        except MessageError as e:
            self.get_logger().error(f'ignored /snake/joint_command ({e.reason}): {e}',
                                    throttle_duration_sec=1.0)
            self._report(0, ERROR, f'setpoint ignored: {e}', e.reason)
            return None
        if (bad := bad_stamp_status(self.get_name(), msg.header.stamp,
                                    'setpoint ignored: header.stamp')) is not None:
            self._status_pub.publish(bad)   # not a ROS time: answered with the stamp as sent
            return None
        stamp = time_to_ns(msg.header.stamp)
        try:
            cmd = joint_state_to_arrays(msg, self.robot.joint_names, require=('position',))
        except MessageError as e:
            self.get_logger().error(f'ignored /snake/joint_command ({e.reason}): {e}',
                                    throttle_duration_sec=1.0)
            self._report(stamp, ERROR, f'setpoint ignored: {e}', e.reason)
            return None
        return stamp, cmd.position, cmd.velocity

    def _apply(self, stamp: int, position: np.ndarray, velocity: np.ndarray | None) -> None:
        """Follow a checked setpoint (stamp ns, positions, velocities or None)."""
        target = np.clip(position, self.robot.lower, self.robot.upper)
        clamped = target != position
        if velocity is not None:
            limit = self.sim.velocity_limit
            velocity = np.where(clamped, 0.0, np.clip(velocity, -limit, limit))
        if clamped.any():
            joints = [self.robot.joint_names[j] for j in np.flatnonzero(clamped)]
            self.get_logger().warn(f'setpoint outside the joint limits of {joints}; clamped',
                                   throttle_duration_sec=1.0)
            self._report(stamp, WARN, f'setpoint clamped to the joint limits of {joints}',
                         'clamped_to_limits',
                         {'joints': joints, 'requested': position[clamped].tolist(),
                          'applied': target[clamped].tolist()})
        self._target = target
        self._target_velocity = velocity
        self._command_ns = self.get_clock().now().nanoseconds
        self._playback.add(stamp, target, velocity)

    def _setpoint(self, now_ns: int):
        """
        Return the setpoint at time now.

        Moved on by the command velocity for up to velocity_timeout, then frozen where it got to
        (so the robot settles there and holds); a stream is played back by its stamps.
        """
        if self._playback.active:
            return self._playback.step()
        if self._target_velocity is None:
            return self._target, None
        elapsed = max(now_ns - self._command_ns, 0)
        if elapsed <= self._velocity_timeout_ns:
            return self._target + self._target_velocity * (elapsed * 1e-9), self._target_velocity
        self._target = np.clip(
            self._target + self._target_velocity * (self._velocity_timeout_ns * 1e-9),
            self.robot.lower, self.robot.upper)
        self._target_velocity = None
        return self._target, None

    def _step(self, target, velocity):
        """
        Return sim.step(target, velocity), without stepping when that is known to change nothing.

        A kinematic step toward a fixed setpoint (no velocity, no stream) that left position,
        velocity and acceleration bit for bit where they were (the robot at rest on it) is a
        fixed point of the tracker: every further step toward the same setpoint returns the
        same state, so it is returned again instead of computed (the tracker and the inverse
        dynamics idle at 100 Hz otherwise). Any other setpoint steps as before.
        """
        if (velocity is None and self._rest is not None
                and np.array_equal(self._rest[0], target)):
            return self._rest[1]
        before = (self.sim.q.tobytes(), self.sim.v.tobytes())
        state = self.sim.step(target, velocity)
        still = (state.q.tobytes(), state.v.tobytes()) == before and not np.any(state.a)
        fixed = self.sim.mode == KINEMATIC and velocity is None and not self._playback.active
        self._rest = (np.array(target, dtype=float), state) if still and fixed else None
        return state

    def _on_tick(self) -> None:
        now = self.get_clock().now().nanoseconds
        # the timer's own grid: this tick was due one period before the next
        if self._next_ns is None:
            self._next_ns = now + self._timer.time_until_next_call() - self._period_ns
        behind = now - self._next_ns
        if behind > MAX_CATCH_UP_NS:
            skipped = behind // self._period_ns
            self.get_logger().warn(f'fell {behind * 1e-9:.3f} s behind; skipping {skipped} states',
                                   throttle_duration_sec=1.0)
            self._next_ns += skipped * self._period_ns
        while self._next_ns <= now:  # one state per grid instant, late ones caught up
            state = self._step(*self._setpoint(self._next_ns))
            self._state_pub.publish(self._state_cdr.encode(self._next_ns, state.q, state.v,
                                                           state.effort))
            self._next_ns += self._period_ns


def main(args=None) -> None:
    spin_node(RobotNode, args, logger_name='robot_node', events=True)


if __name__ == '__main__':
    main()
