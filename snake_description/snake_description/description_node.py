"""
description_node.

Publishes the URDF on /robot_description (latched) and, for every /joint_states, the tip on
/snake/tip and the poses of frames 1..n on /snake/link_poses.

All outputs are in base_link, stamped with the joint state's stamp.

/joint_states are taken raw (serialized) and read with snake_msgs_bridge.cdr_joint_state,
the outputs written as CDR bytes (cdr_geometry): no Python message is built at 100 Hz. A
state that cannot be used is logged with its typed reason (node_inputs.raw_positions_or_log:
the same checks and reasons as for a message; 'bad_cdr' for bytes that hold no JointState)
and otherwise ignored. A state with the same positions as the one before (bit for bit: a
robot at rest) is answered with the previous outputs restamped (cdr_geometry.restamp; the
same bytes FK and encoding would give), so a resting robot costs no FK.
"""
from __future__ import annotations

from rclpy.node import Node
from snake_msgs_bridge import topics
from snake_msgs_bridge.cdr_geometry import PointStampedEncoder, PoseArrayEncoder, restamp
from snake_msgs_bridge.cdr_joint_state import JointStateReader
from snake_msgs_bridge.node_inputs import raw_positions_or_log
from snake_msgs_bridge.parameters import NodeParameters
from snake_msgs_bridge.spin import spin_node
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
        self._reader = JointStateReader(self.model.joint_names)
        self._tip_cdr = PointStampedEncoder(topics.BASE_FRAME)
        self._poses_cdr = PoseArrayEncoder(topics.BASE_FRAME, self.model.n_joints)
        self._last: tuple[bytes, bytes, bytes] | None = None   # (positions, tip, poses) bytes
        self.create_subscription(topics.JOINT_STATES.msg_class, topics.JOINT_STATES.name,
                                 self._on_joint_state, topics.JOINT_STATES.qos, raw=True)
        self._description_pub.publish(String(data=self.urdf))

    def _on_joint_state(self, raw: bytes) -> None:
        got = raw_positions_or_log(self._reader, raw, self.get_logger(), check_stamp=True)
        if got is None:
            return
        stamp, q = got
        key = q.tobytes()
        if self._last is not None and self._last[0] == key:
            tip, poses = restamp(self._last[1], stamp), restamp(self._last[2], stamp)
        else:
            frames = frame_poses(self.model, q)
            tip = self._tip_cdr.encode(stamp, frames[-1, :3, 3])
            poses = self._poses_cdr.encode(stamp, frames[1:])
            self._last = (key, tip, poses)
        self._tip_pub.publish(tip)
        self._poses_pub.publish(poses)


def main(args=None) -> None:
    spin_node(DescriptionNode, args, logger_name='description_node', events=True)


if __name__ == '__main__':
    main()
