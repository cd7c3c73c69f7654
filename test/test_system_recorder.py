"""
The recorder executable as its own process.

A live run recorded across processes, read back without our code (mcap + mcap_ros2, rosbags), and a
clean finish on SIGINT/SIGTERM.
"""
import signal

from geometry_msgs.msg import Twist, Vector3
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from rclpy.duration import Duration
from rosbags.highlevel import AnyReader
from rosbags.typesys import get_typestore, Stores
from sensor_msgs.msg import JointState
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import status_values
from snake_msgs_bridge.geometry import array_to_point_stamped
from snake_msgs_bridge.joint_state import arrays_to_joint_state
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.testing.probe import Probe
from std_msgs.msg import String
import yaml

pytestmark = pytest.mark.system

ACK_TIMEOUT = Duration(seconds=10.0)
JAZZY = get_typestore(Stores.ROS2_JAZZY)
NAMES = ['insertion', 'plane', 'bend_1', 'bend_2', 'bend_3', 'bend_4']


def joint_state(k: int):
    return arrays_to_joint_state(NAMES, np.arange(6) * 0.01 + k * 1e-3,
                                 velocity=np.full(6, k * 0.5), stamp_ns=1_000_000_000 + k)


def read_with_mcap(path):
    """Return topic -> decoded messages, with the mcap reader and mcap_ros2 decoding only."""
    out = {}
    with open(path, 'rb') as f:
        for _, channel, _, msg in make_reader(
                f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            out.setdefault(channel.topic, []).append(msg)
    return out


def read_with_rosbags(path):
    out = {}
    with AnyReader([path]) as reader:
        for connection, _, raw in reader.messages():
            out.setdefault(
                connection.topic, []).append(reader.deserialize(raw, connection.msgtype))
    return out


def test_live_run_is_recorded_and_readable_without_our_code(start_node, tmp_path):
    bag = tmp_path / 'run'
    with Probe('recorder_test_probe') as probe:
        # published before the recorder exists: transient_local, so it must still be captured
        probe.publish(topics.ROBOT_DESCRIPTION, String(data='<robot name="before"/>'))
        proc = start_node('snake_msgs_bridge', 'recorder', params={'output': str(bag)})
        for topic in (topics.JOINT_STATES, topics.IK_REQUEST):
            assert probe.wait_for_subscribers(topic, timeout=20.0), proc.output()
        # the recorder says when it is matched to our publishers (latched status)
        matches = probe.subscribe(topics.RECORDER_STATUS)
        assert probe.spin_until(lambda: matches and all(
            int(status_values(matches[-1])[t.resolved()]) >= 1 for t in (topics.JOINT_STATES,
                                                                         topics.IK_REQUEST)),
            20.0)
        # a burst: a publisher deep enough to keep all 50 until the recorder acknowledges them
        states_pub = probe.node.create_publisher(JointState, topics.JOINT_STATES.name,
                                                 topics.reliable(100))
        for k in range(50):
            states_pub.publish(joint_state(k))
        for k in range(5):
            probe.publish(topics.IK_REQUEST, array_to_point_stamped([0.19, 0.02, 0.13 + k * 1e-3],
                                                                    10 + k, 'base_link'))
        # a publisher that joins late, on a topic whose type the recorder learns from the graph
        with Probe('recorder_late_probe') as late:
            assert late.wait_for_subscribers(topics.TELEOP_CMD_VEL, timeout=20.0), proc.output()
            for k in range(3):
                late.publish(topics.TELEOP_CMD_VEL, Twist(linear=Vector3(x=0.001 * k)))
            assert late.publisher(topics.TELEOP_CMD_VEL).wait_for_all_acked(ACK_TIMEOUT)
            late_info = late.node.get_publishers_info_by_topic(topics.TELEOP_CMD_VEL.name)
            late_hash = str(late_info[0].topic_type_hash)
        for pub in (states_pub, probe.publisher(topics.IK_REQUEST)):
            assert pub.wait_for_all_acked(ACK_TIMEOUT)
        # what rclpy reports for our publishers' types: rosbag2 stores it as type_description_hash
        rclpy_hashes = {name: str(probe.node.get_publishers_info_by_topic(name)[0].topic_type_hash)
                        for name in ('/robot_description', '/joint_states', '/snake/ik/request')}
        rclpy_hashes['/snake/teleop/cmd_vel'] = late_hash
        last_status = matches[-1]
        assert proc.stop() == 0, proc.output()
    out = proc.log_path.read_text()   # output() needs the log still open
    assert 'recording' in out and '/joint_states' in out and '50' in out, out  # the summary

    # the log and the status count the same topics: every one recorded (21 by default)
    # as recorded
    recorded = {t.resolved() for t in topics.ALL_TOPICS if t is not topics.RECORDER_STATUS}
    values = status_values(last_status)
    assert set(values) - {'reason'} == recorded and int(values['/joint_states']) >= 1
    assert last_status.status[0].message.startswith(f'recording {len(recorded)} topics to ')
    assert f'recording {len(recorded)} topics to ' in out.splitlines()[0], out

    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    stored = {t['topic_metadata']['name']: t['topic_metadata']['type_description_hash']
              for t in meta['topics_with_message_count']}
    assert set(stored) == recorded | {'/tf', '/tf_static'}   # + derived from the URDF (tf_frames)
    for name, rihs in rclpy_hashes.items():
        assert rihs.startswith('RIHS01_') and stored[name] == rihs, (name, stored[name], rihs)
    types = {t['topic_metadata']['name']: t['topic_metadata']['type']
             for t in meta['topics_with_message_count']}
    for name, rihs in stored.items():        # the rest (no publisher here): the same type's hash
        assert rihs == JAZZY.hash_rihs01(types[name]), name

    mcap_file = bag / 'run_0.mcap'
    assert (bag / 'metadata.yaml').is_file()
    for reader in (lambda: read_with_mcap(mcap_file), lambda: read_with_rosbags(bag),
                   lambda: read_with_rosbags(mcap_file)):
        msgs = reader()
        assert [m.data for m in msgs['/robot_description']] == ['<robot name="before"/>']
        states = msgs['/joint_states']
        assert len(states) == 50
        for k, m in enumerate(states):
            expected = joint_state(k)
            assert list(m.name) == NAMES
            assert (m.header.stamp.sec * 1_000_000_000
                    + m.header.stamp.nanosec == time_to_ns(expected.header.stamp))
            np.testing.assert_array_equal(np.asarray(m.position), expected.position)
            np.testing.assert_array_equal(np.asarray(m.velocity), expected.velocity)
            assert len(m.effort) == 0
        assert [
            m.point.z for m in msgs['/snake/ik/request']] == [0.13 + k * 1e-3 for k in range(5)]
        assert [m.linear.x for m in msgs['/snake/teleop/cmd_vel']] == [0.0, 0.001, 0.002]
        assert set(msgs) == {'/robot_description', '/joint_states', '/snake/ik/request',
                             '/snake/teleop/cmd_vel'}


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_signal_mid_stream_leaves_a_complete_file(start_node, tmp_path, sig):
    path = tmp_path / 'stream.mcap'
    proc = start_node('snake_msgs_bridge', 'recorder',
                      params={'output': str(path), 'topics': "['/joint_states']"})
    with Probe('recorder_signal_probe') as probe:
        assert probe.wait_for_subscribers(topics.JOINT_STATES, timeout=20.0), proc.output()
        # our writer has matched the recorder's reader; the recorder's latched status says when
        # its reader has matched our writer too (until then the first messages can be lost, and
        # the 200 counted below would not all be the recorder's to keep)
        matches = probe.subscribe(topics.RECORDER_STATUS)
        assert probe.spin_until(lambda: matches and int(
            status_values(matches[-1])[topics.JOINT_STATES.resolved()]) >= 1, 20.0), proc.output()
        sent = []

        def tick():
            k = len(sent)
            probe.publish(topics.JOINT_STATES, joint_state(k))
            sent.append(k)

        # 200 Hz: a recorder the loaded machine delays by up to 250 ms still holds 150 of the
        # 200 sent before the signal (at 500 Hz a 160 ms lag at load 9 left 121)
        probe.node.create_timer(0.005, tick)
        assert probe.spin_until(lambda: len(sent) >= 200, timeout=30.0)
        proc.proc.send_signal(sig)       # while messages keep flowing
        assert probe.spin_until(lambda: not proc.alive(), timeout=20.0)
    assert proc.stop() == 0, proc.log_path.read_text()
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None   # finished, not truncated
        msgs = [msg for _, _, _, msg in reader.iter_decoded_messages()]
    ks = [m.header.stamp.nanosec for m in msgs]   # joint_state(k) is stamped 1 s + k ns
    assert summary.statistics.message_count == len(msgs) >= 150
    # reliable transport: once matched (both ways), nothing is lost from the first up to the stop
    assert ks == list(range(len(ks)))


@pytest.mark.partial_recordings
def test_a_killed_recorder_leaves_its_complete_chunks_and_recover_finishes_them(start_node,
                                                                                tmp_path):
    """
    SIGKILL cannot be handled: the file keeps the chunks that reached the disk and has no summary.

    Recover() makes a finished recording of every whole message, in order from the first, which
    rosbags and mcap + mcap_ros2 read alike (docs/recording.md).
    """
    from pathlib import Path
    import sys
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from recording_readers import check_recording
    from snake_msgs_bridge.recording import RecordingError, recover, summarize

    path = tmp_path / 'killed.mcap'
    proc = start_node('snake_msgs_bridge', 'recorder', params={
        'output': str(path), 'topics': "['/joint_states']", 'chunk_size': 16384,
        'queue_depth': 5000})   # the whole burst fits the recorder's keep-last queue
    with Probe('recorder_kill_probe') as probe:
        assert probe.wait_for_subscribers(topics.JOINT_STATES, timeout=20.0), proc.output()
        pub = probe.node.create_publisher(JointState, topics.JOINT_STATES.name,
                                          topics.reliable(3000))
        for k in range(3000):
            pub.publish(joint_state(k))
        assert pub.wait_for_all_acked(ACK_TIMEOUT)
        probe.spin_for(1.0)                 # the recorder takes them all
        proc.kill()
    with pytest.raises(RecordingError) as e:
        summarize(path)
    assert e.value.reason == 'no_summary'
    summary = recover(path, tmp_path / 'recovered')
    assert check_recording(tmp_path / 'recovered') == summary.counts
    recovered = read_with_rosbags(tmp_path / 'recovered')['/joint_states']
    ks = [m.header.stamp.nanosec for m in recovered]
    # 3000 JointStates are ~0.5 MB: with 16 KiB chunks all but the open chunk reached the disk
    assert ks == list(range(len(ks))) and 2500 <= len(ks) < 3000, len(ks)


def test_a_stop_writes_what_the_readers_hold_but_no_callback_took(tmp_path):
    """
    finish() (the recorder's on_exit, at Ctrl-C) first takes what waits in its readers.

    In process: the recorder subscribes, then its executor stops running it; 20 states are
    published and acknowledged by its reader (DDS has them); finish() and both readers find
    all 20 (before: none, the fresh-clone failure of the live-run test's late publisher).
    """
    from rclpy.parameter import Parameter
    from snake_msgs_bridge.recorder import RecorderNode

    out = tmp_path / 'held.mcap'
    with Probe('recorder_stop_probe') as probe:
        recorder = RecorderNode(context=probe.context, parameter_overrides=[
            Parameter('topics', Parameter.Type.STRING_ARRAY, [topics.JOINT_STATES.name]),
            Parameter('output', Parameter.Type.STRING, str(out))])
        probe.add_node(recorder)
        pub = probe.publisher(topics.JOINT_STATES)
        assert probe.wait_for_subscribers(topics.JOINT_STATES)
        probe.spin_for(0.2)
        probe.executor.remove_node(recorder)   # no callback of it runs from here on
        for k in range(20):
            pub.publish(joint_state(k))
        assert pub.wait_for_all_acked(Duration(seconds=5))
        summary = recorder.finish()
        recorder.destroy_node()
    assert summary.counts.get('/joint_states') == 20, summary.counts
    for msgs in (read_with_mcap(out), read_with_rosbags(out)):
        assert [m.header.stamp.nanosec for m in msgs['/joint_states']] == [
            time_to_ns(joint_state(k).header.stamp) % 1_000_000_000 for k in range(20)]
