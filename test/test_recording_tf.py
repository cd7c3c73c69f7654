"""The recorder derives /tf and /tf_static from /robot_description and /joint_states.

Read back by rosbags with its own Jazzy typestore (tf2_msgs/msg/TFMessage as rosbags
defines it, not our schema text), every link pose composed from /tf_static + /tf equals
the description's DH forward kinematics of the joint state with the same stamp, to
1e-12 m; the channels say they are derived. Start states include q = 0 and both limits.
"""
import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from snake_description import default_model
from snake_description.kinematics import frame_poses
from snake_description.urdf import link_name
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import status_values
from snake_msgs_bridge.joint_state import arrays_to_joint_state
from snake_msgs_bridge.recording import mcap_path
from snake_msgs_bridge.testing.probe import Probe

pytestmark = pytest.mark.system
JAZZY = get_typestore(Stores.ROS2_JAZZY)


def quat_matrix(x, y, z, w) -> np.ndarray:
    """Rotation of a unit quaternion, written out here (not the bridge's helper)."""
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def as_matrix(t) -> np.ndarray:
    T = np.eye(4)
    r, p = t.transform.rotation, t.transform.translation
    T[:3, :3] = quat_matrix(r.x, r.y, r.z, r.w)
    T[:3, 3] = (p.x, p.y, p.z)
    return T


def test_recording_holds_tf_equal_to_fk_of_each_joint_state(start_node, tmp_path):
    model = default_model()
    rng = np.random.default_rng(7)
    configs = [np.zeros(model.n_joints), np.asarray(model.upper, float), np.asarray(model.lower,
                                                                                    float)]
    configs += [rng.uniform(model.lower, model.upper) for _ in range(40)]
    bag = tmp_path / 'run'
    with Probe('tf_recording_probe') as probe:
        recorder = start_node('snake_msgs_bridge', 'recorder', params={'output': str(bag)})
        start_node('snake_description', 'description_node')
        matches = probe.subscribe(topics.RECORDER_STATUS)
        assert probe.wait_for_subscribers(topics.JOINT_STATES, count=2,
                                          timeout=20.0), recorder.output()
        assert probe.spin_until(lambda: matches and all(
            int(status_values(matches[-1]).get(t.resolved(), 0)) >= 1
            for t in (topics.JOINT_STATES, topics.ROBOT_DESCRIPTION)), 20.0)
        for k, q in enumerate(configs):
            msg = arrays_to_joint_state(model.joint_names, q, stamp_ns=5_000_000_000 + 1000 * k)
            probe.publish(topics.JOINT_STATES, msg)
            probe.spin_for(0.005)
        probe.spin_for(1.0)
        assert recorder.stop() == 0, recorder.output()

    with open(mcap_path(bag), 'rb') as f:
        summary = make_reader(f).get_summary()
    channels = {c.topic: c for c in summary.channels.values()}
    for name in ('/tf', '/tf_static'):
        assert channels[name].metadata.get('derived') == 'true'
        assert summary.schemas[channels[name].schema_id].name == 'tf2_msgs/msg/TFMessage'

    tf, static, stamps = [], [], []
    with AnyReader([bag], default_typestore=JAZZY) as reader:
        for conn, _, raw in reader.messages():
            if conn.topic == '/tf':
                tf.append(JAZZY.deserialize_cdr(raw, 'tf2_msgs/msg/TFMessage'))
            elif conn.topic == '/tf_static':
                static.append(JAZZY.deserialize_cdr(raw, 'tf2_msgs/msg/TFMessage'))
            elif conn.topic == topics.JOINT_STATES.resolved():
                s = reader.deserialize(raw, conn.msgtype).header.stamp
                stamps.append(s.sec * 1_000_000_000 + s.nanosec)
    assert len(static) >= 1 and len(tf) == len(stamps) == len(configs)
    fixed = {t.child_frame_id: (t.header.frame_id, as_matrix(t)) for t in static[-1].transforms}
    W = np.eye(4)
    W[:3, :3] = model.world_R_base
    W[:3, 3] = model.mount_xyz
    for k, msg in enumerate(tf):
        stamp = msg.transforms[0].header.stamp
        stamp_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        q = configs[(stamp_ns - 5_000_000_000) // 1000]
        edges = dict(fixed)
        edges.update({t.child_frame_id: (t.header.frame_id, as_matrix(t)) for t in msg.transforms})
        assert len(msg.transforms) == model.n_joints

        def pose(frame):
            if frame not in edges:
                return np.eye(4)            # the root, world
            parent, T = edges[frame]
            return pose(parent) @ T

        expected = frame_poses(model, q)
        for i in range(1, model.n_joints + 1):
            got = pose(link_name(i))
            want = W @ expected[i]
            assert np.abs(got[:3, 3] - want[:3, 3]).max() <= 1e-12, (k, i)
            assert np.abs(got[:3, :3] - want[:3, :3]).max() <= 1e-12, (k, i)
