"""description_node in process: private context, the node plus a probe on one executor."""
import numpy as np
import pytest
from snake_description import default_model, frame_poses
from snake_description.description_node import DescriptionNode
from snake_msgs_bridge import topics
from snake_msgs_bridge.geometry import pose_to_matrix
from snake_msgs_bridge.joint_state import arrays_to_joint_state
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.testing.probe import Probe

MODEL = default_model()


@pytest.fixture
def probe_and_node():
    probe = Probe('description_probe')
    node = DescriptionNode(context=probe.context)
    probe.add_node(node)
    yield probe, node
    node.destroy_node()
    probe.close()


def test_late_subscriber_receives_urdf(probe_and_node):
    probe, node = probe_and_node
    probe.spin_for(0.2)  # the node has published long before anyone listens
    urdfs = probe.subscribe(topics.ROBOT_DESCRIPTION)
    assert probe.spin_until(lambda: urdfs, timeout=5.0)
    assert urdfs[0].data == node.urdf and '<robot name=' in urdfs[0].data


def test_joint_state_yields_tip_and_link_poses_with_its_stamp(probe_and_node):
    probe, _ = probe_and_node
    tips, poses = probe.subscribe(topics.TIP), probe.subscribe(topics.LINK_POSES)
    assert probe.wait_for_subscribers(topics.JOINT_STATES)
    q = np.array([0.001, 0.3, 0.5, -0.4, 0.2, 0.1])
    # names deliberately out of order: the node must match by name
    order = [3, 0, 5, 1, 4, 2]
    msg = arrays_to_joint_state([MODEL.joint_names[k] for k in order], q[order], stamp_ns=42_000_000_007)
    probe.publish(topics.JOINT_STATES, msg)
    assert probe.spin_until(lambda: tips and poses, timeout=5.0)
    expected = frame_poses(MODEL, q)
    tip = tips[0]
    assert time_to_ns(tip.header.stamp) == 42_000_000_007 and tip.header.frame_id == 'base_link'
    np.testing.assert_allclose([tip.point.x, tip.point.y, tip.point.z], expected[-1, :3, 3], atol=1e-12)
    assert len(poses[0].poses) == MODEL.n_joints
    for i, pose in enumerate(poses[0].poses, start=1):
        np.testing.assert_allclose(pose_to_matrix(pose), expected[i], atol=1e-12)


@pytest.mark.parametrize('names, position', [
    (['insertion', 'plane', 'bend_1', 'bend_2', 'bend_3', 'elbow'], [0.0] * 6),
    (['insertion', 'plane', 'bend_1', 'bend_2', 'bend_3'], [0.0] * 5),
    (['insertion', 'plane', 'bend_1', 'bend_2', 'bend_3', 'bend_4'], [0.0, float('nan'), 0, 0, 0, 0]),
    (['insertion', 'plane', 'bend_1', 'bend_2', 'bend_3', 'bend_4'], [0.0, float('inf'), 0, 0, 0, 0]),
    (['insertion', 'plane', 'bend_1', 'bend_2', 'bend_3', 'bend_4'], [0.0] * 4),
])
def test_bad_joint_states_are_rejected_and_the_node_keeps_serving(probe_and_node, names, position):
    from sensor_msgs.msg import JointState
    probe, _ = probe_and_node
    tips = probe.subscribe(topics.TIP)
    assert probe.wait_for_subscribers(topics.JOINT_STATES)
    probe.publish(topics.JOINT_STATES, JointState(name=names, position=position))
    good = arrays_to_joint_state(MODEL.joint_names, np.zeros(6), stamp_ns=7)
    probe.publish(topics.JOINT_STATES, good)
    assert probe.spin_until(lambda: tips, timeout=5.0)
    probe.spin_for(0.2)
    assert len(tips) == 1 and time_to_ns(tips[0].header.stamp) == 7
    np.testing.assert_allclose([tips[0].point.x, tips[0].point.y, tips[0].point.z], [0.32, 0, 0.1], atol=1e-15)
