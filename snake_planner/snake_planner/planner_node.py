"""planner_node: collision-free cycloidal trajectories through tip via-points, streamed.

- /snake/plan/request (geometry_msgs/PoseArray, base_link, orientations ignored): plan from
  the current /joint_states (while streaming: from where the current motion comes to rest,
  so the new request pre-empts it without a jump in position or velocity; right after our
  motion ended: from its last setpoint, which the robot is still settling on) through the
  points, avoiding the obstacles of /snake/obstacles.
- Time law (parameter `profile`): 'stop_at_via_points' (default, the paper's) streams the
  plan as planned, one rest-to-rest cycloid per segment; 'smooth' re-times the same
  waypoints as one cycloid-timed C2 spline at rest only at its ends (smooth.timed_plan:
  limits and clearance proven before anything streams). When smoothing refuses a plan, the
  per-via-point motion streams instead and the status says so (profile
  'stop_at_via_points', smooth_refused: the reason). Pre-emption, obstacle re-checks,
  last-setpoint resume and the watchdog below work the same for both.
- /snake/plan/trajectory (JointTrajectory, latched): the motion, sampled every sample_dt s
  (positions, velocities, accelerations; smooth.sample_times), stamped like the request.
- /snake/plan/status (DiagnosticArray, stamped like the request): OK with the plan report
  (planning time, min clearance and where, duration, peak speed/acceleration fractions of
  the motion streamed; with profile 'smooth' also `profile`, the one that ran, and the
  smooth_* report or smooth_refused; the default's values are unchanged) or
  ERROR with 'reason' (e.g. wrong_frame, non_finite, no_joint_state, stale_joint_states,
  no_obstacles, blocked, no_transition, unreachable), 'via_index', 'link', 'obstacle',
  'best_clearance_m'.
- /snake/joint_command (JointState: position + velocity) at rate_hz while a motion runs.
- When /snake/obstacles changes so that the rest of the running motion would come closer
  than the margin, the motion is brought to rest within the acceleration limits and the
  remaining via-points are re-planned: a second status for the same request, reason
  'replanned' (OK) or the planning failure (ERROR, the robot stays stopped).
- Stale inputs: when no valid /joint_states arrived for longer than joint_state_timeout s
  of this node's own running time (see _stale_joint_states), a running motion stops
  streaming (no further command; robot_node then settles on the last setpoint and holds
  it) with a second status for its request, ERROR 'stale_joint_states', and the rest
  setpoint is forgotten: the next request is planned from fresh /joint_states (a restarted
  robot reports its initial pose, not where the old one stood). Requests while the states
  are stale are refused with the same reason.
"""
from __future__ import annotations

import dataclasses
from collections import deque

import numpy as np
from rclpy.node import Node
from snake_description.model_file import declare_model
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import ERROR, OK, bad_stamp_status, make_status
from snake_msgs_bridge.errors import MessageError
from snake_msgs_bridge.geometry import check_frame, point_to_array
from snake_msgs_bridge.joint_state import arrays_to_joint_state
from snake_msgs_bridge.node_inputs import positions_or_log
from snake_msgs_bridge.parameters import NodeParameters
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.trajectory import arrays_to_joint_trajectory
from snake_msgs_bridge.spin import spin_node

from .collision import CollisionWorld
from .obstacle_topic import obstacles_from_marker_array
from .obstacles import same_obstacles
from .planning import PlannerOptions, PlanningError, plan
from .smooth import PROFILES, rest_is_clear, then, timed_plan
from .timing import Trajectory


class PlannerNode(Node):

    def __init__(self, **kwargs):
        super().__init__('planner_node', **kwargs)
        params = NodeParameters(self)
        declare = params.declare
        self.model = declare_model(params)
        rate_hz = declare(
            'rate_hz',
            100.0,
            'Rate of /snake/joint_command setpoints while streaming (Hz)',
            lo=1.0,
            hi=1000.0,
        )
        self.options = PlannerOptions()

        def option(name, cast):
            def apply(value):
                self.options = dataclasses.replace(self.options, **{name: cast(value)})

            return apply

        def attribute(name, cast):
            def apply(value):
                setattr(self, name, cast(value))

            return apply

        option('speed_scale', float)(
            declare(
                'speed_scale',
                1.0,
                'Fraction of every joint velocity and acceleration limit the cycloids may use '
                '(for the next plan)',
                lo=0.01,
                hi=1.0,
                apply=option('speed_scale', float),
            )
        )
        self.margin = declare(
            'margin',
            float(self.model.clearance_margin),
            'Clearance kept between every link '
            'capsule and every obstacle (m; for the next plan and obstacle re-check)',
            lo=0.0,
            hi=0.05,
            apply=self._set_margin,
        )
        option('n_h', int)(
            declare(
                'n_h',
                12,
                'IK candidates sampled per family member (heights h of the mid-point; for the next plan)',
                lo=2,
                hi=200,
                apply=option('n_h', int),
            )
        )

        def held(value):
            return None if value < 0 else float(value)

        option('insertion', held)(
            declare(
                'insertion',
                -1.0,
                'Insertion held while planning (m; for the next plan); negative: hold the '
                'current insertion',
                lo=-1.0,
                hi=1.0,
                apply=option('insertion', held),
            )
        )
        self.sample_dt = declare(
            'sample_dt',
            0.01,
            'Sample period of the published /snake/plan/trajectory (s)',
            lo=0.001,
            hi=1.0,
            apply=attribute('sample_dt', float),
        )
        self.max_via_points = declare(
            'max_via_points',
            1000,
            'Largest number of via-points one request may hold (planning blocks the node '
            'for about 1-2 ms per via-point)',
            lo=1,
            hi=100000,
            apply=attribute('max_via_points', int),
        )
        self.resume_tolerance = declare(
            'resume_tolerance',
            0.5,
            "A request after our motion ended starts from that motion's last setpoint "
            'when every joint of /joint_states is within this of it (m or rad; the robot is still settling) and '
            'no other node has commanded the robot since; else from /joint_states',
            lo=0.0,
            hi=1.0,
            apply=attribute('resume_tolerance', float),
        )
        self.joint_state_timeout = declare(
            'joint_state_timeout',
            0.5,
            'Longest silence of /joint_states (s, valid messages only) before they '
            'count as stale: a running motion stops streaming (ERROR stale_joint_states), the last setpoint is '
            'forgotten and requests are refused until /joint_states arrive again',
            lo=0.05,
            hi=60.0,
            apply=attribute('joint_state_timeout', float),
        )
        self.require_obstacles = declare(
            'require_obstacles',
            True,
            'Refuse to plan until /snake/obstacles has ' 'been received',
            apply=attribute('require_obstacles', bool),
        )
        self.profile = declare(
            'profile',
            PROFILES[0],
            f'Time law of the streamed motion (for the next plan), one of {list(PROFILES)}: '
            "stop_at_via_points (the paper's: a cycloid per segment, at rest at every via-point) or smooth (one "
            'cycloid-timed spline through the same waypoints, at rest only at its ends; a plan it refuses '
            'streams stop_at_via_points, status value smooth_refused)',
            choices=PROFILES,
            apply=attribute('profile', str),
        )
        self._period_ns = int(round(1e9 / float(rate_hz)))

        self.world = CollisionWorld(self.model, (), margin=self.margin)
        self._have_obstacles = False
        self._joint_q: np.ndarray | None = None
        # Staleness of /joint_states: when the last valid one arrived (node clock, ns), how
        # long this node has been listening since (ns, see _stale_joint_states), when its
        # timer last ran, and whether the silence has been acted on.
        self._joint_ns: int | None = None
        self._silent_ns = 0
        self._tick_ns: int | None = None
        self._stale = False
        self._motion = None   # timing.Trajectory, smooth.SmoothTrajectory or smooth.Chain
        self._t0_ns = 0
        self._via: np.ndarray | None = None
        self._via_times: np.ndarray | None = None
        self._request_stamp = 0
        # Where our last motion came to rest, while no other node has commanded the robot
        # since: a new motion starts there (the robot settles on it), not at the lagging
        # /joint_states, so the setpoint stream stays continuous.
        self._rest: np.ndarray | None = None
        self._own_stamps: deque = deque(maxlen=4096)
        self._own_set: set = set()

        self._traj_pub = self.create_publisher(topics.PLAN_TRAJECTORY.msg_class, topics.PLAN_TRAJECTORY.name,
                                               topics.PLAN_TRAJECTORY.qos)
        self._status_pub = self.create_publisher(topics.PLAN_STATUS.msg_class, topics.PLAN_STATUS.name,
                                                 topics.PLAN_STATUS.qos)
        self._cmd_pub = self.create_publisher(topics.JOINT_COMMAND.msg_class, topics.JOINT_COMMAND.name,
                                              topics.JOINT_COMMAND.qos)
        self.create_subscription(topics.JOINT_STATES.msg_class, topics.JOINT_STATES.name, self._on_joint_state,
                                 topics.JOINT_STATES.qos)
        self.create_subscription(topics.OBSTACLES.msg_class, topics.OBSTACLES.name, self._on_obstacles,
                                 topics.OBSTACLES.qos)
        self.create_subscription(topics.PLAN_REQUEST.msg_class, topics.PLAN_REQUEST.name, self._on_request,
                                 topics.PLAN_REQUEST.qos)
        self.create_subscription(topics.JOINT_COMMAND.msg_class, topics.JOINT_COMMAND.name, self._on_command,
                                 topics.JOINT_COMMAND.qos)
        self.create_timer(self._period_ns * 1e-9, self._on_tick)

    def _set_margin(self, margin: float) -> None:
        """A new clearance margin: the collision world rebuilt around the same obstacles."""
        self.margin = float(margin)
        self.world = CollisionWorld(self.model, self.world.obstacles, margin=self.margin)

    # --- inputs ----------------------------------------------------------------------------

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _on_joint_state(self, msg) -> None:
        q = positions_or_log(msg, self.model.joint_names, self.get_logger())
        if q is None:
            return
        self._joint_q = q
        self._joint_ns, self._silent_ns = self._now_ns(), 0
        if self._stale:
            self._stale = False
            self.get_logger().info(f'{topics.JOINT_STATES.name} arrive again')

    def _stale_joint_states(self, now: int) -> dict | None:
        """None while /joint_states are fresh; else the status values saying how old the last
        one is (s). Stale means: no valid message for longer than joint_state_timeout of this
        node's listening time, which each tick advances by the time since the previous tick
        (or since the last state, if later), at most two periods. A stall of this node itself
        (planning a long request, a loaded machine) leaves the states queued unread, so it
        does not count as the robot's silence.

        The first time the states are stale, the rest setpoint is forgotten and a running
        motion stops streaming with an ERROR status 'stale_joint_states' for its request."""
        if self._joint_ns is None or self._silent_ns <= self.joint_state_timeout * 1e9:
            return None
        values = {'joint_state_age_s': (now - self._joint_ns) * 1e-9,
                  'joint_state_timeout_s': self.joint_state_timeout}
        if not self._stale:
            self._stale = True
            self._rest = None
            what = self._silence(values)
            if self._motion is not None:
                failed = self._via is None   # only the stop after a failed plan: its ERROR is sent already
                self._set_motion(None, now, None, None)
                if failed:
                    self.get_logger().error(f'{what}: stopped streaming {topics.JOINT_COMMAND.name}')
                else:
                    self._error(self._request_stamp, 'stale_joint_states',
                                f'{what}: stopped streaming {topics.JOINT_COMMAND.name}; the next request starts '
                                f'from fresh {topics.JOINT_STATES.name}', {**values, 'event': 'stale_inputs'})
            else:
                self.get_logger().warning(f'{what}: the next request starts from fresh {topics.JOINT_STATES.name}')
        return values

    @staticmethod
    def _silence(values: dict) -> str:
        return (f'no valid {topics.JOINT_STATES.name} for {values["joint_state_age_s"]:.3f} s '
                f'(joint_state_timeout {values["joint_state_timeout_s"]:g} s)')

    def _on_command(self, msg) -> None:
        """A setpoint on /snake/joint_command that we did not send: someone else (e.g.
        teleoperation) commands the robot, so our rest setpoint no longer says where it is."""
        if (msg.header.stamp.sec, msg.header.stamp.nanosec) not in self._own_set:
            self._rest = None

    def _on_obstacles(self, msg) -> None:
        try:
            obstacles = obstacles_from_marker_array(msg)
        except MessageError as e:
            self.get_logger().error(f'ignored /snake/obstacles ({e.reason}): {e}')
            return
        first = not self._have_obstacles
        self._have_obstacles = True
        if not first and same_obstacles(obstacles, self.world.obstacles):
            return
        self.world = CollisionWorld(self.model, obstacles, margin=self.margin)
        self.get_logger().info(f'{len(obstacles)} obstacles')
        if self._motion is not None:
            self._check_running_motion()

    def _on_request(self, msg) -> None:
        if (bad := bad_stamp_status(self.get_name(), msg.header.stamp)) is not None:
            self._status_pub.publish(bad)   # not a ROS time: answered with the stamp as sent
            return
        stamp = time_to_ns(msg.header.stamp)
        try:
            check_frame(msg.header.frame_id, topics.BASE_FRAME)
            if not msg.poses:
                raise MessageError('empty_request', 'the request holds no via-points')
            if len(msg.poses) > self.max_via_points:
                raise MessageError('too_many_via_points', f'the request holds {len(msg.poses)} via-points; '
                                                          f'at most {self.max_via_points} (max_via_points)')
            P = np.array([point_to_array(pose.position) for pose in msg.poses])
        except MessageError as e:
            self._error(stamp, e.reason, f'rejected plan request: {e}')
            return
        if self.require_obstacles and not self._have_obstacles:
            self._error(stamp, 'no_obstacles', f'no obstacle set received on {topics.OBSTACLES.name} yet')
            return
        now = self._now_ns()
        if (stale := self._stale_joint_states(now)) is not None:
            self._error(stamp, 'stale_joint_states', f'refused plan request: {self._silence(stale)}', stale)
            return
        if self._motion is not None:
            prefix, source = self._motion.stop_at((now - self._t0_ns) * 1e-9, self.model), 'preempted'
            if not prefix.pieces:   # our motion is already at rest there (its last setpoint)
                self._rest = prefix.end
        elif self._rest is not None and self._joint_q is not None and \
                np.all(np.abs(self._joint_q - self._rest) <= self.resume_tolerance):
            prefix, source = Trajectory(self.model.joint_names, self._rest, []), 'last_setpoint'
        elif self._joint_q is not None:
            prefix, source = Trajectory(self.model.joint_names, self._joint_q, []), 'joint_states'
        else:
            self._error(stamp, 'no_joint_state', f'no {topics.JOINT_STATES.name} received yet')
            return
        self._request_stamp = stamp
        self._start(prefix, P, stamp, now, {'start': source})

    # --- planning and streaming ------------------------------------------------------------

    def _start(self, prefix, P: np.ndarray, stamp: int, now: int, extra: dict, ok_reason: str = 'ok') -> bool:
        """Plan from the end of `prefix` (a motion that ends at rest) through P, timed by the
        profile; stream prefix + motion (or only the prefix, i.e. come to rest, when planning
        fails). Publishes the trajectory and one status."""
        try:
            result = plan(self.world, prefix.end, P, self.options)
        except PlanningError as e:
            self._set_motion(prefix if prefix.pieces else None, now, None, None)
            self._error(stamp, e.reason, str(e), {'via_index': e.via_index, 'link': e.link, 'obstacle': e.obstacle,
                                                  'best_clearance_m': e.best_clearance_m, **extra})
            return False
        timed = timed_plan(self.world, result, self.profile, self.options.speed_scale)
        if timed.refused is not None:
            self.get_logger().warning(f'smooth profile refused ({timed.refused.reason}): {timed.refused}; '
                                      f'streaming the motion that stops at every via-point')
        if not prefix.pieces:
            # From rest: the motion's clock starts once the plan exists. Starting it at the
            # request would make the first setpoint jump ahead by the planning time.
            now = self._now_ns()
        motion = then(prefix, timed.trajectory)
        self._set_motion(motion, now, P, prefix.duration + timed.via_times)
        sampled = motion.sample(self.sample_dt)
        self._traj_pub.publish(arrays_to_joint_trajectory(self.model.joint_names, sampled.t, sampled.q,
                                                          sampled.qd, sampled.qdd, stamp_ns=stamp))
        r, v = result.report, timed.values
        message = (f'{len(P)} via-points planned in {r.planning_time_s * 1e3:.1f} ms: {v["duration_s"]:.3f} s of '
                   f'motion, min clearance {v["min_clearance_m"] * 1e3:.2f} mm ({v["min_clearance_link"]} to '
                   f'{v["min_clearance_obstacle"] or "nothing"}), {r.n_intermediate} intermediate configurations')
        if self.profile != PROFILES[0]:
            v = {**v, 'profile': timed.profile}
            message += (f'; smooth ({r.duration_s:.3f} s stopping at every via-point)' if timed.refused is None
                        else f'; stopping at every via-point: smooth refused ({timed.refused.reason})')
        self._status_pub.publish(make_status(self.get_name(), stamp, OK, message, ok_reason,
                                             {**v, 'motion_duration_s': motion.duration, **extra},
                                             topics.BASE_FRAME))
        return True

    def _set_motion(self, motion: Trajectory | None, now: int, via, via_times) -> None:
        """The motion to stream from time `now` (ns), the via-points it goes through (None
        for a stop) and when it reaches them (s from now)."""
        self._motion, self._t0_ns, self._via, self._via_times = motion, now, via, via_times

    def _error(self, stamp: int, reason: str, message: str, values: dict | None = None) -> None:
        self.get_logger().error(message)
        self._status_pub.publish(make_status(self.get_name(), stamp, ERROR, message, reason, values,
                                             topics.BASE_FRAME))

    def _check_running_motion(self) -> None:
        """After an obstacle change: if the rest of the motion would break the margin, stop
        within limits and re-plan the via-points not reached yet."""
        now = self._now_ns()
        t = (now - self._t0_ns) * 1e-9
        motion = self._motion
        if not 0.0 <= t <= motion.duration or rest_is_clear(self.world, motion, t):
            return
        if self._via is None:
            self.get_logger().warning('obstacles changed: the motion already coming to rest breaks the margin')
            return
        stop = motion.stop_at(t, self.model)
        remaining = self._via[self._via_times > t]
        if len(remaining) == 0:
            remaining = self._via[-1:]
        self.get_logger().warning(f'obstacles changed: the running motion would break the margin; '
                                  f'stopping and re-planning {len(remaining)} via-points')
        self._start(stop, remaining, self._request_stamp, now, {'event': 'obstacles_changed'}, 'replanned')

    def _on_tick(self) -> None:
        now = self._now_ns()
        if self._tick_ns is not None and self._joint_ns is not None:
            self._silent_ns += min(max(now - max(self._tick_ns, self._joint_ns), 0), 2 * self._period_ns)
        self._tick_ns = now
        if self._stale_joint_states(now) is not None or self._motion is None:
            return
        t = (now - self._t0_ns) * 1e-9
        q, qd, _ = self._motion.evaluate(np.array([t]))
        msg = arrays_to_joint_state(self.model.joint_names, q[0], qd[0], stamp_ns=now)
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if len(self._own_stamps) == self._own_stamps.maxlen:
            self._own_set.discard(self._own_stamps[0])
        self._own_stamps.append(key)
        self._own_set.add(key)
        self._cmd_pub.publish(msg)
        self._rest = None
        if t >= self._motion.duration:
            self._motion = None
            self._rest = q[0]


def main(args=None) -> None:
    spin_node(PlannerNode, args, logger_name='planner_node')


if __name__ == '__main__':
    main()
