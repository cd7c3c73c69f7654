"""
URDF parsing, link placement and /tf derivation against independent readers.

URDF parsing and link placement (urdf_kinematics) against pinocchio's own URDF parser and FK, and
/tf derivation (tf_frames) read back with rosbags' Jazzy typestore.
"""
import numpy as np
import pinocchio as pin
import pytest
from rclpy.serialization import serialize_message
from rosbags.typesys import get_typestore, Stores
from snake_description import default_model
from snake_description.urdf import generate_urdf
from snake_msgs_bridge.joint_state import arrays_to_joint_state
from snake_msgs_bridge.tf_frames import decode_tf, TF_STATIC_TOPIC, TF_TOPIC, TfDeriver
from snake_msgs_bridge.urdf_kinematics import parse_urdf, UrdfError
from std_msgs.msg import String

JAZZY = get_typestore(Stores.ROS2_JAZZY)


def test_link_poses_equal_pinocchio_fk_of_the_same_urdf():
    model = default_model()
    text = generate_urdf(model)
    robot = parse_urdf(text)
    pm = pin.buildModelFromXML(text)
    data = pm.createData()
    rng = np.random.default_rng(3)
    qs = [np.zeros(6), np.asarray(model.upper), np.asarray(model.lower)] + \
        [rng.uniform(model.lower, model.upper) for _ in range(200)]
    assert robot.joint_names == tuple(model.joint_names)
    for q in qs:
        pin.framesForwardKinematics(pm, data, q)
        poses = robot.link_transforms(dict(zip(model.joint_names, q)))
        for link in robot.links:
            M = data.oMf[pm.getFrameId(link)]
            assert np.abs(poses[link][:3, 3] - M.translation).max() <= 1e-12, link
            assert np.abs(poses[link][:3, :3] - M.rotation).max() <= 1e-12, link


@pytest.mark.parametrize('text, reason', [
    ('<robot', 'bad_xml'),
    ('<model/>', 'not_urdf'),
    ('<robot name="r"/>', 'not_urdf'),
    ('<robot><link name="a"/><link name="b"/></robot>', 'not_a_tree'),
    ('<robot><link name="a"/><joint name="j" type="floating"><parent link="a"/><child '
     'link="a"/></joint></robot>',
     'unsupported_joint'),
    ('<robot><link name="a"/><joint name="j" type="fixed"><parent link="a"/><child '
     'link="x"/></joint></robot>',
     'unknown_link'),
    ('<robot><link name="a"/><link name="b"/><joint name="j" type="revolute"><parent link="a"/>'
     '<child link="b"/><axis xyz="0 0 0"/></joint></robot>', 'bad_value'),
    ('<robot><link name="a"/><link name="b"/><joint name="j" type="fixed"><parent link="a"/>'
     '<child link="b"/><origin xyz="0 nan 0"/></joint></robot>', 'bad_value'),
])
def test_bad_urdf_gives_a_reason(text, reason):
    with pytest.raises(UrdfError) as e:
        parse_urdf(text)
    assert e.value.reason == reason


def _cdr(msg) -> bytes:
    """CDR of a message as rosbags writes it (rclpy's serialize_message may pad)."""
    return serialize_message(msg)


def test_deriver_keeps_states_until_the_description_and_counts_bad_ones():
    model = default_model()
    deriver = TfDeriver('/robot_description', '/joint_states')
    q = np.array([0.001, 0.2, -0.3, 0.4, 0.5, -0.6])
    early = _cdr(arrays_to_joint_state(model.joint_names, q, stamp_ns=42))
    assert deriver.feed('/joint_states', early) == []
    out = deriver.feed('/robot_description', _cdr(String(data=generate_urdf(model))))
    assert [t for t, _ in out] == [TF_STATIC_TOPIC, TF_TOPIC]      # the early state is answered
    moving = decode_tf(out[1][1])
    assert len(moving) == 6 and all(stamp == 42 for _, _, stamp, _ in moving)
    msg = JAZZY.deserialize_cdr(out[1][1], 'tf2_msgs/msg/TFMessage')     # rosbags' own definition
    assert [t.header.frame_id for t in msg.transforms][:2] == ['base_link', 'link_1']
    bad = arrays_to_joint_state(model.joint_names, q, stamp_ns=43)
    bad.position[2] = float('nan')
    assert deriver.feed('/joint_states', _cdr(bad)) == []
    assert deriver.errors == {'non_finite': 1}
    odd = arrays_to_joint_state(['plane', 'gripper'], [0.1, 0.2], stamp_ns=44)
    out = deriver.feed('/joint_states', _cdr(odd))
    assert len(decode_tf(out[0][1])) == 1 and deriver.errors['unknown_joint'] == 1
    assert deriver.feed('/robot_description', _cdr(String(data='<robot name="x"/>'))) == []
    # the last good URDF stays
    assert deriver.errors['not_urdf'] == 1 and deriver.robot is not None
