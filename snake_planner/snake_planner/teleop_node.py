"""
teleop_node: topic-based teleoperation of the tip.

teleop_node: topic-based teleoperation of the tip (see teleop.py for the control law,
docs/teleop.md for the user's view).

Inputs: /snake/teleop/cmd_vel (geometry_msgs/Twist, or TwistStamped with `stamped`), the
tip's linear velocity in base_link times `speed_scale` (angular parts are ignored, said so
once); /snake/teleop/target (PointStamped, base_link) an absolute tip goal (re-sent or
streamed goals are goal updates); /snake/teleop/master (PoseStamped, base_link axes: a master
handle's position, orientation ignored and said once) with /snake/teleop/clutch (std_msgs/Bool,
True = engaged), scaled by `motion_scale` and low-passed at `tremor_cutoff_hz`;
/joint_states (the pose to start from); /snake/obstacles (clearance is kept from them; before
the first set, while the topic has a publisher, a motion from rest waits for it: WARN
'no_obstacles').
Output on the core's grid of `rate_hz` (a motion from rest starts at once when a command
arrives, `react_immediately`): /snake/joint_command (position + velocity, model joint order,
stamped with its grid instant) while moving, and /snake/teleop/status (DiagnosticArray;
'reason' is one of teleop.REASONS or a bad input's reason) whenever the reason changes and
every `status_period` s while moving. With `joint_state_timeout` > 0 (the launch file sets
0.5 s), /joint_states silent for longer brake a running motion to rest (one ERROR
'stale_joint_states') and commands are refused with that reason until they arrive again.
"""
from __future__ import annotations

import time

from geometry_msgs.msg import TwistStamped
import numpy as np
from rclpy.node import Node
from snake_description.model_file import declare_model
from snake_msgs_bridge import topics
from snake_msgs_bridge.cdr_joint_state import after_stamp, JointStateReader
from snake_msgs_bridge.diagnostics import ERROR, make_status, OK, WARN
from snake_msgs_bridge.errors import MessageError
from snake_msgs_bridge.geometry import check_frame, point_to_array, twist_to_arrays
from snake_msgs_bridge.joint_state import arrays_to_joint_state
from snake_msgs_bridge.node_inputs import raw_positions_or_log
from snake_msgs_bridge.parameters import at_startup, NodeParameters
from snake_msgs_bridge.spin import spin_node

from .obstacle_topic import obstacles_from_marker_array
from .teleop import (CLUTCH, IDLE, OK as REASON_OK, PLANNING, STALE, TeleopConfig, TeleopCore,
                     TIMEOUT)


COMMAND_HISTORY = 100   # setpoints (1 s at 100 Hz) the /snake/joint_command writer keeps
OBSTACLE_WAIT_S = 5.0   # longest hold of a motion for the first obstacle set (s)


class TeleopNode(Node):

    def __init__(self, **kwargs):
        super().__init__('teleop_node', **kwargs)
        params = NodeParameters(self)
        declare = params.declare
        self.model = declare_model(params)
        p = {}
        p['rate_hz'] = declare('rate_hz', 100.0, 'Control rate (Hz)', lo=1.0, hi=1000.0)
        p['stamped'] = declare(
            'stamped',
            False,
            'cmd_vel is geometry_msgs/TwistStamped (else Twist), as ' 'teleop_twist_keyboard',
        )
        p['speed_scale'] = declare(
            'speed_scale',
            1.0,
            'Factor from cmd_vel linear values to tip velocity '
            '(m/s per unit; from the next cmd_vel on)',
            lo=0.0,
            hi=10.0,
            apply=self._set_speed_scale,
        )
        p['max_tip_speed'] = declare(
            'max_tip_speed', 0.02, 'Tip speed limit (m/s)', lo=1e-5, hi=1.0
        )
        p['tip_acceleration'] = declare(
            'tip_acceleration',
            0.5,
            'Tip acceleration limit (m/s^2): starts and ' 'stops ramp with it',
            lo=1e-3,
            hi=100.0,
        )
        p['command_timeout'] = declare(
            'command_timeout',
            0.1,
            'A cmd_vel older than this (s) no longer ' 'counts: the tip stops smoothly',
            lo=0.001,
            hi=10.0,
        )
        p['margin'] = declare(
            'margin',
            -1.0,
            'Clearance to keep from obstacles (m); negative: the model ' 'clearance margin',
            lo=-1.0,
            hi=0.1,
        )
        p['target_tolerance'] = declare(
            'target_tolerance',
            1e-5,
            'Distance (m) at which a tip target counts ' 'as reached',
            lo=1e-9,
            hi=0.01,
        )
        p['react_immediately'] = declare(
            'react_immediately',
            True,
            'A motion from rest starts as soon as a command arrives (else at the '
            "next timer tick; setpoints are on the core's fixed grid either way)",
        )
        p['status_period'] = declare(
            'status_period',
            0.5,
            'Period (s) of status reports while moving (changes ' 'are reported at once)',
            lo=0.01,
            hi=60.0,
            apply=self._set_status_period,
        )
        p['motion_scale'] = declare(
            'motion_scale', 0.2,
            'Master mode: tip displacement per master displacement (0.2 = 5:1)', lo=0.001, hi=10.0)
        p['tremor_cutoff_hz'] = declare(
            'tremor_cutoff_hz', 4.0,
            'Master mode: cut-off (Hz) of the first-order low-pass on the master position',
            lo=0.1, hi=1000.0)
        self._set_require_obstacles(declare(
            'require_obstacles', False,
            'No motion before the first valid /snake/obstacles set (commands wait, WARN '
            "'no_obstacles'); for a stack that runs obstacle_node, as the launch file does "
            '(false: a motion waits for the set only while a publisher of it is known, at most '
            f'{OBSTACLE_WAIT_S:g} s)', apply=self._set_require_obstacles))
        self._joint_state_timeout = 0.0
        self._last_state_mono: int | None = None   # time.monotonic_ns() of the last valid state
        self._stale_reported = False
        self._set_joint_state_timeout(declare(
            'joint_state_timeout', 0.0,
            'Longest silence of /joint_states (s, valid messages only) before they count as '
            "stale: a motion brakes to rest within the limits (one ERROR 'stale_joint_states', "
            'its braking steps say the same) and commands are refused with that reason until '
            '/joint_states arrive again; 0 never (robot_node itself coasts, then holds, on a '
            'silent command stream). The launch file sets 0.5, as planner_node has',
            lo=0.0, hi=60.0, apply=self._set_joint_state_timeout))
        overrides = {k: p[k] for k in ('rate_hz', 'max_tip_speed', 'tip_acceleration',
                                       'command_timeout', 'target_tolerance', 'motion_scale',
                                       'tremor_cutoff_hz')}
        if p['margin'] >= 0.0:
            overrides['margin'] = p['margin']
        self.core = TeleopCore(
            self.model,
            at_startup(
                'bad_parameter', 'teleop_node', TeleopConfig.for_model, self.model, **overrides
            ),
        )
        self._set_speed_scale(p['speed_scale'])
        self._react = p['react_immediately']
        self._set_status_period(p['status_period'])
        self._last_status_ns = 0
        self._last_message = ''
        self._have_obstacles = False      # a valid set has arrived
        self._wait_ended = False          # waited OBSTACLE_WAIT_S once (without require_...)
        self._obstacle_wait_ns: int | None = None   # when a motion began waiting for the set
        self._angular_reported = self._orientation_reported = False
        self._clutch_said = False         # the clutch's state was reported (or changed)

        # a deeper writer history than the topic's 10 (depth is no part of QoS matching):
        # setpoints caught up after a stall go out in a burst, and a reliable keep-last
        # writer would drop the oldest of it
        self._command_pub = self.create_publisher(
            topics.JOINT_COMMAND.msg_class, topics.JOINT_COMMAND.name,
            topics.deeper(topics.JOINT_COMMAND.qos, COMMAND_HISTORY))
        self._status_pub = self.create_publisher(
            topics.TELEOP_STATUS.msg_class, topics.TELEOP_STATUS.name, topics.TELEOP_STATUS.qos)
        cmd = topics.TELEOP_CMD_VEL_STAMPED if p['stamped'] else topics.TELEOP_CMD_VEL
        self.create_subscription(cmd.msg_class, cmd.name, self._on_cmd_vel, cmd.qos)
        self.create_subscription(topics.TELEOP_TARGET.msg_class, topics.TELEOP_TARGET.name,
                                 self._on_target, topics.TELEOP_TARGET.qos)
        self.create_subscription(topics.TELEOP_MASTER.msg_class, topics.TELEOP_MASTER.name,
                                 self._on_master, topics.TELEOP_MASTER.qos)
        self.create_subscription(topics.TELEOP_CLUTCH.msg_class, topics.TELEOP_CLUTCH.name,
                                 self._on_clutch, topics.TELEOP_CLUTCH.qos)
        # taken raw (cdr_joint_state): no Python message built 100 times a second
        self._reader = JointStateReader(self.model.joint_names)
        # while the cycle sleeps, a state whose bytes after the stamp repeat the last one
        # (the robot at rest) only counts as an arrival: _on_joint_state
        self._resting_state: bytes | None = None
        self.create_subscription(topics.JOINT_STATES.msg_class, topics.JOINT_STATES.name,
                                 self._on_joint_state, topics.JOINT_STATES.qos, raw=True)
        self._obstacles_sub = self.create_subscription(
            topics.OBSTACLES.msg_class, topics.OBSTACLES.name, self._on_obstacles,
            topics.OBSTACLES.qos)
        # the cycle runs while something is commanded; idle, the timer is cancelled and an
        # input wakes it (no work on the clock while nothing is commanded)
        self._timer = self.create_timer(1.0 / p['rate_hz'], self._on_timer)
        self._sleeping = False   # the timer is cancelled (kept here: is_canceled() locks)

    def _set_speed_scale(self, scale: float) -> None:
        self._speed_scale = float(scale)

    def _set_require_obstacles(self, required: bool) -> None:
        self._require_obstacles = bool(required)
        self._obstacle_wait_ns = None     # a wait from here on is said anew

    def _set_joint_state_timeout(self, seconds: float) -> None:
        self._joint_state_timeout = float(seconds)

    def _set_status_period(self, seconds: float) -> None:
        self._status_period_ns = int(seconds * 1e9)

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _report(self, level: int, reason: str, message: str, stamp: int | None = None,
                **values) -> None:
        """Publish a status stamped ``stamp`` (ns; default now) and remember it."""
        stamp = self._now_ns() if stamp is None else stamp
        self._last_status_ns, self._last_message = stamp, message
        self._status_pub.publish(make_status(self.get_name(), stamp, level, message, reason,
                                             values,
                                             topics.BASE_FRAME))

    def _reject(self, source: str, e: MessageError) -> None:
        self._report(ERROR, e.reason, f'ignored {source}: {e}')
        self.get_logger().error(f'ignored {source} ({e.reason}): {e}', throttle_duration_sec=1.0)

    # --- inputs ----------------------------------------------------------------------------

    def _on_cmd_vel(self, msg) -> None:
        self._wake()
        try:
            if isinstance(msg, TwistStamped):
                if msg.header.frame_id:
                    check_frame(msg.header.frame_id, topics.BASE_FRAME)
                msg = msg.twist
            linear, angular = twist_to_arrays(msg)
        except MessageError as e:
            self._reject(topics.TELEOP_CMD_VEL.name, e)
            return
        if self.core.q is None:
            self._reject(topics.TELEOP_CMD_VEL.name, _NO_STATE)
            return
        if self._refused_as_stale(topics.TELEOP_CMD_VEL.name):
            return
        if np.any(angular) and not self._angular_reported:
            self._angular_reported = True
            self.get_logger().warn('cmd_vel angular parts are ignored: teleoperation moves the '
                                   'tip position only')
        self.core.command_velocity(linear * self._speed_scale, self._now_ns())
        if self._react:
            self._on_timer()

    def _on_target(self, msg) -> None:
        self._wake()
        try:
            check_frame(msg.header.frame_id, topics.BASE_FRAME)
            target = point_to_array(msg.point)
        except MessageError as e:
            self._reject(topics.TELEOP_TARGET.name, e)
            return
        if self._refused_as_stale(topics.TELEOP_TARGET.name):
            return
        if self.core.q is None:
            # an absolute goal needs no pose: it is kept and approached once one arrives
            self._report(WARN, 'no_joint_state', 'target kept: it is approached once '
                         f'{topics.JOINT_STATES.name} arrives')
        self.core.command_target(target, self._now_ns())
        if self._react:
            self._on_timer()

    def _on_master(self, msg) -> None:
        self._wake()
        try:
            check_frame(msg.header.frame_id, topics.BASE_FRAME)
            position = point_to_array(msg.pose.position)
        except MessageError as e:
            self._reject(topics.TELEOP_MASTER.name, e)
            return
        if self.core.q is None:
            self._reject(topics.TELEOP_MASTER.name, _NO_STATE)
            return
        if self._refused_as_stale(topics.TELEOP_MASTER.name):
            return
        o = msg.pose.orientation
        if (o.x, o.y, o.z, o.w) != (0.0, 0.0, 0.0, 1.0) and not self._orientation_reported:
            self._orientation_reported = True
            self.get_logger().warn('master orientation is ignored: teleoperation moves the tip '
                                   'position only')
        self.core.command_master(position, self._now_ns())
        if not self.core.master.engaged and not self._clutch_said:
            self._clutch_said = True      # samples before the first engage: said once
            self._report(OK, CLUTCH, 'clutch released: master samples move nothing until '
                         f'{topics.TELEOP_CLUTCH.name} engages it')
        if self._react:
            self._on_timer()

    def _on_clutch(self, msg) -> None:
        self._wake()
        self._clutch_said = True
        self.core.set_clutch(bool(msg.data), self._now_ns())
        self._report(OK, 'clutch_engaged' if msg.data else CLUTCH,
                     'clutch engaged: the tip follows the master' if msg.data
                     else 'clutch released: the tip holds, the master moves freely')
        if self._react:
            self._on_timer()

    def _on_joint_state(self, raw: bytes) -> None:
        """
        Take a serialized /joint_states.

        While the cycle sleeps, a state equal to the last one but for its stamp changes
        nothing the core holds (the core saw the same positions and nothing ran since; any
        input wakes the cycle and ends this), so it only counts as an arrival.
        """
        if self._resting_state is not None and after_stamp(raw) == self._resting_state:
            self._last_state_mono, self._stale_reported = time.monotonic_ns(), False
            return
        self._resting_state = None
        got = raw_positions_or_log(self._reader, raw, self.get_logger())
        if got is None:
            return
        q = got[1]
        self._last_state_mono, self._stale_reported = time.monotonic_ns(), False
        was_none = self.core.q is None
        self.core.set_joint_state(q)
        if self._sleeping:
            if was_none or self.core.wants_motion(self._now_ns()):
                self._wake()   # a goal kept until the pose was known, or the tip moved off it
            else:
                self._resting_state = after_stamp(raw)

    def _on_obstacles(self, msg) -> None:
        try:
            obstacles = obstacles_from_marker_array(msg)
        except MessageError as e:
            self._reject(topics.OBSTACLES.name, e)
            return
        self.core.set_obstacles(obstacles)
        if not self._have_obstacles:
            self._have_obstacles = True
            self._wake()   # a motion held for the first set starts now

    # --- the control cycle -----------------------------------------------------------------

    def _wake(self) -> None:
        self._resting_state = None
        if self._sleeping:
            self._sleeping = False
            self._timer.reset()

    def _waiting_for_obstacles(self) -> bool:
        """
        Hold a motion from rest until the first obstacle set, while one is expected.

        Expected: always with `require_obstacles` (no motion before the first valid
        /snake/obstacles set, however long it takes, also when it is set after an earlier
        wait ended), else while a publisher of it is known
        (obstacle_node is up, its latched set not yet here). Planned without the obstacles, a
        target's line and guide could lead the tip where the set, arriving a moment later,
        blocks it (seen: the tip stopped short, 'stalled', 70-130 mm from the goal, the links
        already inside an obstacle). WARN 'no_obstacles' when the wait begins. Without
        `require_obstacles`, after OBSTACLE_WAIT_S without a valid set (a publisher whose
        sets are rejected, or one that sent before we subscribed and keeps no history) the
        motion starts without obstacles, said once (WARN 'no_obstacles' again) and never held
        again; with no publisher known it starts without obstacles at once. A motion already
        running goes on (its checks take the set when it comes).
        """
        now = self._now_ns()
        if self._have_obstacles or not self.core.idle or not self.core.wants_motion(now):
            return False
        if not self._require_obstacles and (self._wait_ended or not self._obstacle_source_known()):
            return False
        if self._obstacle_wait_ns is None:
            self._obstacle_wait_ns = now
            why = 'require_obstacles is set' if self._require_obstacles else \
                'a publisher is known'
            self._report(WARN, 'no_obstacles', f'a command waits for {topics.OBSTACLES.name}: '
                         f'{why}, no obstacle set has arrived yet', stamp=now)
        if self._require_obstacles or now - self._obstacle_wait_ns < OBSTACLE_WAIT_S * 1e9:
            return True
        self._wait_ended = True   # waited long enough: from here on never again
        self._report(WARN, 'no_obstacles', f'no valid {topics.OBSTACLES.name} set after '
                     f'{OBSTACLE_WAIT_S:g} s: moving without obstacles', stamp=now)
        return False

    def _obstacle_source_known(self) -> bool:
        """
        Tell whether a publisher of /snake/obstacles is known: matched or in the graph.

        Both, because each can lag the other on a loaded machine: the subscription's matched
        publishers come from DDS discovery, the graph from the ROS discovery topic (seen: the
        data path matched, the graph still without obstacle_node, so a motion started without
        the set and drove the links into the obstacle that came 1 s later).
        """
        return self._obstacles_sub.get_publisher_count() > 0 \
            or self.count_publishers(topics.OBSTACLES.name) > 0

    def _silence_s(self) -> float:
        """Return the seconds since the last valid /joint_states (0 before the first)."""
        if self._last_state_mono is None:
            return 0.0
        return (time.monotonic_ns() - self._last_state_mono) * 1e-9

    def _stale(self) -> bool:
        """
        Tell whether /joint_states went silent for longer than joint_state_timeout.

        The first time in a silence: one ERROR 'stale_joint_states', and the core brakes
        what runs to rest (TeleopCore.halt).
        """
        if self._joint_state_timeout <= 0.0 or self._silence_s() <= self._joint_state_timeout:
            self._stale_reported = False  # a silence the timeout (set live) no longer covers
            return False
        if not self._stale_reported:
            self._stale_reported = True
            message = str(self._stale_error())
            self.core.halt(STALE)
            self._report(ERROR, STALE, message, silence_s=round(self._silence_s(), 3))
            self.get_logger().error(message)
            self._wake()                  # the braking steps, if a motion ran
        return True

    def _refused_as_stale(self, source: str) -> bool:
        """Refuse a command from `source` while /joint_states are stale (an ERROR each)."""
        if not self._stale():
            return False
        self._reject(source, self._stale_error())
        return True

    def _stale_error(self) -> MessageError:
        return MessageError(STALE, f'no {topics.JOINT_STATES.name} for '
                                   f'{self._silence_s():.2f} s (joint_state_timeout '
                                   f'{self._joint_state_timeout:g} s): the tip brakes to rest, '
                                   'commands are refused until they arrive again')

    def _on_timer(self) -> None:
        if self._waiting_for_obstacles():
            return
        self._stale()
        now = self._now_ns()
        before = self.core.reason
        steps = self.core.step(now)
        if not steps:
            if before != self.core.reason == IDLE:
                self._report(OK, IDLE, 'at rest')
            elif before != self.core.reason:
                # a goal given up: the reason stays until the next command
                self._report(WARN, self.core.reason, _stopped_short(self.core.reason))
            idle = self.core.reason == IDLE and self.core.q is not None
            if idle and not self.core.wants_motion(now):
                self._timer.cancel()   # idle: the next input wakes the cycle
                self._sleeping = True
            return
        for step in steps:
            msg = arrays_to_joint_state(self.model.joint_names, step.q, step.qd,
                                        stamp_ns=step.t_ns)
            self._command_pub.publish(msg)
        step = steps[-1]
        message = self._message(step.reason)   # a change of it (e.g. slowed -> stopped) too
        if step.reason != before or message != self._last_message \
                or now - self._last_status_ns >= self._status_period_ns:
            level = OK if step.reason in _OK_REASONS else WARN
            speed = float(np.linalg.norm(step.tip_velocity))
            self._report(level, step.reason, message,
                         tip_speed_mps=speed,
                         clearance_m=step.clearance)
            if level == WARN:
                self.get_logger().warn(f'teleoperation limited: {step.reason}',
                                       throttle_duration_sec=1.0)

    def _message(self, reason: str) -> str:
        """
        Say what a reason means now.

        A limit on the line says 'slowed' while the tip moves and 'stopped' only at rest; a
        goal given up (or stopped short, unreachable) says 'stopped short of the goal'.
        """
        at_rest = self.core.at_rest
        if at_rest and self.core.gave_up is not None:
            return _stopped_short(reason)
        if reason in _LINE_LIMITS:
            return ('stopped on the line: ' if at_rest else 'slowed on the line: ') \
                + _LINE_LIMITS[reason]
        if at_rest and reason in _RESTING:
            return _RESTING[reason]     # braked (or never moved)
        return _MESSAGES.get(reason, reason)


def _stopped_short(reason: str) -> str:
    text = _LINE_LIMITS.get(reason) or _AT_REST.get(reason) or _MESSAGES.get(reason, reason)
    return 'stopped short of the goal: ' + text


_NO_STATE = MessageError('no_joint_state', f'no {topics.JOINT_STATES.name} received yet: the '
                                           'tip pose is unknown')

_OK_REASONS = (REASON_OK, IDLE, TIMEOUT, CLUTCH, PLANNING)

#: what limits the motion on the line ('slowed on the line: ' / 'stopped on the line: ' ...)
_LINE_LIMITS = {
    'workspace_boundary': 'the next point is outside the workspace',
    'joint_limits': 'it needs a joint beyond its limit (or another IK member)',
    'clearance': 'the clearance margin to an obstacle',
}

#: reasons whose message differs at rest, short of the goal
_AT_REST = {
    'unreachable': 'the goal is out of reach: at the nearest reachable point',
}

#: reasons whose message says 'at rest' once the tip is there (_MESSAGES while braking)
_RESTING = {
    'timeout': 'no command for longer than the timeout: at rest',
    STALE: 'no /joint_states for longer than joint_state_timeout: at rest',
}

_MESSAGES = {
    'ok': 'moving as commanded',
    'idle': 'at rest',
    'planning': 'a command arrived: planning its motion from rest',
    'timeout': 'no command for longer than the timeout: braking to rest',
    STALE: 'no /joint_states for longer than joint_state_timeout: braking to rest',
    'singular': 'less than a tenth of the commanded progress: a singular pose (joint limits bind)',
    'stalled': 'less than a tenth of the commanded progress',
    'joint_space': 'the straight line is blocked: moving in joint space to an IK member of '
                   'the goal',
    'unreachable': 'the goal is out of reach: heading for the nearest reachable point',
    'clutch_released': 'clutch released: the tip holds',
    'member_change': 'slowed on the line: changing to another IK family member at a joint limit',
}


def main(args=None) -> None:
    spin_node(TeleopNode, args, logger_name='teleop_node', events=True)


if __name__ == '__main__':
    main()
