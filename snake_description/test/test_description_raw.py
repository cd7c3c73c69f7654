"""
description_node's raw /joint_states path: bytes that hold no JointState are rejected.

The node keeps serving: a good state after them still yields its tip, and the published
tip and link poses are what rclpy decodes to the FK of the state (frame_poses).
"""
import numpy as np
from sensor_msgs.msg import JointState
from snake_description import default_model, frame_poses
from snake_description.description_node import DescriptionNode
from snake_msgs_bridge import topics
from snake_msgs_bridge.cdr_joint_state import encode_joint_state
from snake_msgs_bridge.geometry import pose_to_matrix
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.testing.probe import Probe

MODEL = default_model()


def test_garbage_bytes_are_rejected_and_the_node_keeps_serving():
    probe = Probe('description_raw_probe')
    node = DescriptionNode(context=probe.context)
    probe.add_node(node)
    try:
        tips, poses = probe.subscribe(topics.TIP), probe.subscribe(topics.LINK_POSES)
        assert probe.wait_for_subscribers(topics.JOINT_STATES)
        pub = probe.node.create_publisher(JointState, topics.JOINT_STATES.name,
                                          topics.JOINT_STATES.qos)
        good = encode_joint_state(MODEL.joint_names, np.full(6, 0.1), stamp_ns=9)
        for bad in (b'\x00\x01\x00\x00' + bytes(5), good[:-8], b'\x05\x05' + good[2:]):
            pub.publish(bad)
        q = np.array([0.002, -0.2, 0.3, 0.1, -0.1, 0.05])
        pub.publish(encode_joint_state(MODEL.joint_names, q, stamp_ns=11))
        assert probe.spin_until(lambda: tips and poses, timeout=5.0)
        probe.spin_for(0.2)
        assert len(tips) == 1 and time_to_ns(tips[0].header.stamp) == 11
        expected = frame_poses(MODEL, q)
        np.testing.assert_allclose([tips[0].point.x, tips[0].point.y, tips[0].point.z],
                                   expected[-1, :3, 3], atol=1e-15)
        for i, pose in enumerate(poses[0].poses, start=1):
            np.testing.assert_allclose(pose_to_matrix(pose), expected[i], atol=1e-12)
    finally:
        node.destroy_node()
        probe.close()


def test_a_resting_robot_gets_each_state_answered_with_its_own_stamp_and_fk():
    """Repeated positions (a robot at rest) reuse the previous outputs, restamped: same values."""
    probe = Probe('description_rest_probe')
    node = DescriptionNode(context=probe.context)
    probe.add_node(node)
    try:
        tips, poses = probe.subscribe(topics.TIP), probe.subscribe(topics.LINK_POSES)
        assert probe.wait_for_subscribers(topics.JOINT_STATES)
        pub = probe.node.create_publisher(JointState, topics.JOINT_STATES.name,
                                          topics.JOINT_STATES.qos)
        rest = np.array([0.002, -0.2, 0.3, 0.1, -0.1, 0.05])
        moved = rest + np.array([0.001, 0.05, -0.1, 0.02, 0.0, 0.01])
        sent = [(21, rest), (22, rest), (23, rest), (24, moved), (25, moved), (26, rest)]
        for stamp, q in sent:
            pub.publish(encode_joint_state(MODEL.joint_names, q, np.zeros(6), stamp_ns=stamp))
            probe.spin_for(0.02)
        assert probe.spin_until(lambda: len(tips) == len(sent) and len(poses) == len(sent), 5.0)
        for (stamp, q), tip, pose_array in zip(sent, tips, poses):
            expected = frame_poses(MODEL, q)
            assert time_to_ns(tip.header.stamp) == stamp
            assert time_to_ns(pose_array.header.stamp) == stamp
            np.testing.assert_allclose([tip.point.x, tip.point.y, tip.point.z],
                                       expected[-1, :3, 3], atol=1e-15)
            for i, pose in enumerate(pose_array.poses, start=1):
                np.testing.assert_allclose(pose_to_matrix(pose), expected[i], atol=1e-12)
    finally:
        node.destroy_node()
        probe.close()
