"""description_node: publishes the URDF on /robot_description (latched) and, for every
/joint_states, the tip on /snake/tip and the poses of frames 1..n on /snake/link_poses.

All outputs are in base_link, stamped with the joint state's stamp.
"""
from __future__ import annotations

from rclpy.node import Node
from snake_msgs_bridge import topics
from snake_msgs_bridge.errors import MessageError
from snake_msgs_bridge.geometry import array_to_point_stamped, matrices_to_pose_array
from snake_msgs_bridge.joint_state import joint_state_to_arrays
from snake_msgs_bridge.parameters import NodeParameters, at_startup
from snake_msgs_bridge.stamps import NS_PER_S, time_to_ns
from snake_msgs_bridge.spin import spin_node
from std_msgs.msg import String

from .kinematics import frame_poses
from .model import load_model
from .urdf import generate_urdf


class DescriptionNode(Node):

    def __init__(self, **kwargs):
        super().__init__('description_node', **kwargs)
        params = NodeParameters(self)
        path = (
            params.declare(
                'model_file',
                '',
                'Robot YAML (empty: the built-in snake.yaml of ' 'snake_description)',
            )
            or None
        )
        self.model = at_startup('bad_model_file', 'model_file', load_model, path)
        self.urdf = generate_urdf(self.model)

        self._description_pub = self.create_publisher(
            String, topics.ROBOT_DESCRIPTION.name, topics.ROBOT_DESCRIPTION.qos)
        self._tip_pub = self.create_publisher(
            topics.TIP.msg_class, topics.TIP.name, topics.TIP.qos)
        self._poses_pub = self.create_publisher(
            topics.LINK_POSES.msg_class, topics.LINK_POSES.name, topics.LINK_POSES.qos)
        self.create_subscription(topics.JOINT_STATES.msg_class, topics.JOINT_STATES.name,
                                 self._on_joint_state, topics.JOINT_STATES.qos)
        self._description_pub.publish(String(data=self.urdf))

    def _on_joint_state(self, msg) -> None:
        try:
            q = joint_state_to_arrays(msg, self.model.joint_names).position
        except MessageError as e:
            self.get_logger().error(f'rejected /joint_states ({e.reason}): {e}', throttle_duration_sec=1.0)
            return
        if msg.header.stamp.sec < 0 or msg.header.stamp.nanosec >= NS_PER_S:   # not a ROS time
            self.get_logger().error(f'rejected /joint_states: stamp ({msg.header.stamp.sec} s, '
                                    f'{msg.header.stamp.nanosec} ns) is not a non-negative ROS time',
                                    throttle_duration_sec=1.0)
            return
        stamp = time_to_ns(msg.header.stamp)
        poses = frame_poses(self.model, q)
        self._tip_pub.publish(array_to_point_stamped(poses[-1, :3, 3], stamp, topics.BASE_FRAME))
        self._poses_pub.publish(matrices_to_pose_array(poses[1:], stamp, topics.BASE_FRAME))


def main(args=None) -> None:
    spin_node(DescriptionNode, args, logger_name='description_node')


if __name__ == '__main__':
    main()
