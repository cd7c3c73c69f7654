"""
viewer: the live 3D operator page in the browser (viser), a thin ROS client.

    viewer [--ros-args -p port:=8080 -p host:=127.0.0.1 -p clearance_margin:=0.002]

Serves http://<host>:<port>/ showing the robot of /robot_description (any URDF) posed by
/joint_states, the obstacles of /snake/obstacles with their clearance shell, the planned
tip path, IK requests and answers and every node's latest status; the page's controls
publish on the stack's own topics (teleop target, plan request, zero twist, obstacle
update). All topic names come from snake_msgs_bridge.topics. Bad input (an unusable
URDF, rejected markers) is reported on /snake/viewer/status (DiagnosticArray, `reason`)
and the node keeps serving. Scene logic lives in viewer_app / scene_shapes (no rclpy).
"""
from __future__ import annotations

from geometry_msgs.msg import Pose, PoseArray, Twist, TwistStamped
import numpy as np
from rclpy.node import Node
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import ERROR, make_status, OK, status_level, status_values, WARN
from snake_msgs_bridge.geometry import array_to_point_stamped, point_to_array
from snake_msgs_bridge.markers import marker_array_to_specs, specs_to_marker_array
from snake_msgs_bridge.parameters import NodeParameters
from snake_msgs_bridge.spin import spin_node, StartupError
from snake_msgs_bridge.stamps import ns_to_time, time_to_ns
from snake_msgs_bridge.trajectory import joint_trajectory_to_arrays
from snake_msgs_bridge.urdf_kinematics import UrdfError

from .viewer_app import Outputs, ViewerApp

VIEWER_STATUS = topics.VIEWER_STATUS
STATUS_TOPICS = (topics.ROBOT_STATUS, topics.IK_STATUS, topics.DYNAMICS_STATUS,
                 topics.OBSTACLES_STATUS,
                 topics.PLAN_STATUS, topics.TELEOP_STATUS, topics.RECORDER_STATUS)


class ViewerNode(Node):
    """Feeds a ViewerApp from the topics and publishes what its controls send."""

    def __init__(self, **kwargs):
        super().__init__('viewer', **kwargs)
        params = NodeParameters(self)
        port = params.declare('port', 8080, 'TCP port of the page', lo=1, hi=65535)
        host = params.declare('host', '127.0.0.1',
                              'Address the page is served on (default localhost only)')
        margin = params.declare('clearance_margin', 0.002,
                                'Clearance margin (m) drawn as a translucent shell around each '
                                'obstacle; 0 hides it', lo=0.0, hi=1.0,
                                apply=lambda v: self.app.set_margin(float(v)))
        params.declare('stamped', False,
                       'Stop button publishes TwistStamped instead of Twist (match teleop_node)')
        display_rate = params.declare('display_rate', 60.0,
                                      'Most joint states drawn per second (Hz): each draw shows '
                                      'the latest state received, so a slow page or a loaded '
                                      'machine never lags behind the robot', lo=1.0, hi=1000.0)
        refresh_rate = params.declare('refresh_rate', 5.0,
                                      'Rate (Hz) of the trace and status panel redraw',
                                      lo=0.5, hi=50.0)
        self._stamped = self.get_parameter('stamped').value
        cmd = topics.TELEOP_CMD_VEL_STAMPED if self._stamped else topics.TELEOP_CMD_VEL
        self.target_publisher = self._publisher(topics.TELEOP_TARGET)
        self._pub_plan = self._publisher(topics.PLAN_REQUEST)
        self._pub_cmd = self._publisher(cmd)
        self._pub_obstacles = self._publisher(topics.OBSTACLES_UPDATE)
        self._pub_status = self._publisher(VIEWER_STATUS)
        try:
            self.app = ViewerApp(host=host, port=port,
                                 margin=margin,
                                 base_frame=topics.BASE_FRAME,
                                 outputs=Outputs(target=self._send_target, plan=self._send_plan,
                                                 stop=self._send_stop,
                                                 obstacles=self._send_obstacles))
        except OSError as e:
            raise StartupError(f'cannot serve the page on host {host}, port {port}: {e}') from None
        self.url = f'http://{host}:{self.app.port}/'
        for t, callback in ((topics.ROBOT_DESCRIPTION, self._on_description),
                            (topics.JOINT_STATES, self._on_joint_state),
                            (topics.OBSTACLES, self._on_obstacles),
                            (topics.PLAN_TRAJECTORY, self._on_trajectory),
                            (topics.PLAN_REQUEST, self._on_plan_request),
                            (topics.IK_REQUEST, self._on_ik_request),
                            (topics.IK_SOLUTION, self._on_ik_solution),
                            *((t, self._on_status) for t in STATUS_TOPICS)):
            self.create_subscription(t.msg_class, t.name, callback, t.qos)
        self._ik_levels: dict[int, int] = {}
        self.create_timer(1.0 / refresh_rate, self.app.refresh)
        self.create_timer(1.0, self._report_serving)
        self._latest_state = None
        self.received = 0
        self.create_timer(1.0 / display_rate, self._draw_latest)
        self.get_logger().info(f'viewer page at {self.url}')
        self._report(OK, f'serving {self.url}', 'ok', {'url': self.url})

    def _publisher(self, t: topics.Topic):
        return self.create_publisher(t.msg_class, t.name, t.qos)

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _report(self, level: int, message: str, reason: str, values: dict | None = None) -> None:
        self._pub_status.publish(make_status(self.get_name(), self._now_ns(), level, message,
                                             reason, values))
        if level != OK:
            self.get_logger().warn(f'{reason}: {message}', throttle_duration_sec=2.0)

    def _report_serving(self) -> None:
        """Once a second: the URL, the pages connected and the joint states shown (count, rate)."""
        self._report(OK, f'serving {self.url}', 'ok', {
            'url': self.url, 'clients': len(self.app.server.get_clients()),
            'shown': self.app.frames.shown, 'received': self.received,
            'shown_rate_hz': round(self.app.frames.rate(), 2), 'errors': len(self.app.errors)})

    # --- inputs ---------------------------------------------------------------------------

    def _on_description(self, msg) -> None:
        try:
            self.app.set_robot(msg.data)
        except UrdfError as e:
            self._report(ERROR, f'/robot_description is no usable URDF: {e}', e.reason)
            return
        robot = self.app.robot
        self._report(OK,
                     f'robot {robot.name!r}: {len(robot.links)} links, '
                     f'{len(robot.joint_names)} joints',
                     'ok', {'url': self.url, 'links': len(robot.links)})

    def _on_joint_state(self, msg) -> None:
        if len(msg.name) != len(msg.position) or not np.all(np.isfinite(msg.position)):
            self._report(WARN, f'joint state not shown: {len(msg.name)} names, '
                               f'positions {list(msg.position)}', 'bad_joint_state')
            return
        self.received += 1
        self._latest_state = msg

    def _draw_latest(self) -> None:
        """Draw the latest joint state, if a new one came since the last draw."""
        msg, self._latest_state = self._latest_state, None
        if msg is not None:
            self.app.set_joint_state(msg.name, msg.position)

    def _on_obstacles(self, msg) -> None:
        specs, rejected = marker_array_to_specs(msg, topics.BASE_FRAME)
        self.app.set_obstacles(specs)
        if rejected:
            self._report(WARN, f'{len(rejected)} obstacle markers not shown: '
                               + '; '.join(str(r.error) for r in rejected[:3]), 'rejected_markers')

    def _on_trajectory(self, msg) -> None:
        if not msg.points:
            return
        names = list(msg.joint_names)
        try:
            arrays = joint_trajectory_to_arrays(msg, names)
        except ValueError as e:
            self._report(WARN, f'planned trajectory not shown: {e}', getattr(e, 'reason',
                                                                             'bad_trajectory'))
            return
        self.app.set_trajectory(names, arrays.positions)

    def _on_plan_request(self, msg) -> None:
        self.app.set_plan_request([point_to_array(p.position) for p in msg.poses])

    def _on_ik_request(self, msg) -> None:
        try:
            p = point_to_array(msg.point)
        except ValueError:
            return
        self.app.ik_request(time_to_ns(msg.header.stamp), p)

    def _on_ik_solution(self, msg) -> None:
        key = time_to_ns(msg.header.stamp)
        reached = self.app.reached_by(list(msg.name), list(msg.position))
        self.app.ik_result(key, self._ik_levels.pop(key, OK), reached)

    def _on_status(self, msg) -> None:
        if not msg.status:
            return
        level, values = status_level(msg), status_values(msg)
        name = msg.status[0].name
        self.app.set_status(name, level, msg.status[0].message, values)
        if name == 'ik_node':
            key = time_to_ns(msg.header.stamp)
            if level != OK:
                self.app.ik_result(key, level, None)
            else:
                self._ik_levels[key] = level
                while len(self._ik_levels) > 1000:
                    self._ik_levels.pop(next(iter(self._ik_levels)))

    # --- outputs (called from the page's threads) -----------------------------------------

    def _send_target(self, p) -> None:
        self.target_publisher.publish(array_to_point_stamped(p, self._now_ns(), topics.BASE_FRAME))

    def _send_plan(self, points) -> None:
        msg = PoseArray()
        msg.header.stamp = ns_to_time(self._now_ns())
        msg.header.frame_id = topics.BASE_FRAME
        for p in points:
            pose = Pose()
            pose.position.x, pose.position.y, pose.position.z = (float(v) for v in p)
            pose.orientation.w = 1.0
            msg.poses.append(pose)
        self._pub_plan.publish(msg)

    def _send_stop(self) -> None:
        if self._stamped:
            msg = TwistStamped()
            msg.header.stamp = ns_to_time(self._now_ns())
            msg.header.frame_id = topics.BASE_FRAME
        else:
            msg = Twist()
        self._pub_cmd.publish(msg)

    def _send_obstacles(self, specs) -> None:
        self._pub_obstacles.publish(specs_to_marker_array(specs, self._now_ns(),
                                                          topics.BASE_FRAME))

    def destroy_node(self):
        self.app.close()
        return super().destroy_node()


def main(args=None) -> None:
    spin_node(lambda: ViewerNode(), args, logger_name='viewer')


if __name__ == '__main__':
    main()
