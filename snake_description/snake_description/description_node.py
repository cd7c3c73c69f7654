"""
description_node.

Publishes the URDF on /robot_description (latched) and, for every /joint_states, the tip on
/snake/tip and the poses of frames 1..n on /snake/link_poses.

All outputs are in base_link, stamped with the joint state's stamp.
"""
from __future__ import annotations

from rclpy.node import Node
from snake_msgs_bridge import topics
from snake_msgs_bridge.geometry import array_to_point_stamped, matrices_to_pose_array
from snake_msgs_bridge.node_inputs import positions_or_log
from snake_msgs_bridge.parameters import NodeParameters
from snake_msgs_bridge.spin import spin_node
from snake_msgs_bridge.stamps import time_to_ns
from std_msgs.msg import String

from .kinematics import frame_poses
from .model_file import declare_model
from .urdf import generate_urdf


class DescriptionNode(Node):

    def __init__(self, **kwargs):
        super().__init__('description_node', **kwargs)
        params = NodeParameters(self)
        self.model = declare_model(params)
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
        q = positions_or_log(msg, self.model.joint_names, self.get_logger(), check_stamp=True)
        if q is None:
            return
        stamp = time_to_ns(msg.header.stamp)
        poses = frame_poses(self.model, q)
        self._tip_pub.publish(array_to_point_stamped(poses[-1, :3, 3], stamp, topics.BASE_FRAME))
        self._poses_pub.publish(matrices_to_pose_array(poses[1:], stamp, topics.BASE_FRAME))


def main(args=None) -> None:
    spin_node(DescriptionNode, args, logger_name='description_node')


if __name__ == '__main__':
    main()
