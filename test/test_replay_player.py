"""The replayer executable as its own process, on a recording of test/data: every message
arrives byte for byte with its original spacing (from receive stamps), topic filter and
ROS remapping work, --loop runs until SIGINT; rosbags-convert reads our bag folders."""
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from snake_msgs_bridge import topics
from snake_msgs_bridge.recording import RecordingWriter, read_messages
from snake_msgs_bridge.testing.probe import Probe

pytestmark = pytest.mark.system

DATA = Path(__file__).resolve().parent / 'data'


def raw_collector(probe, name, msg_class, qos):
    box = []
    probe.node.create_subscription(msg_class, name, lambda data, info: box.append((data, info['received_timestamp'])),
                                   qos, raw=True)
    return box


def test_replayer_process_plays_the_recording_with_its_timing(start_node):
    path = DATA / 'plan_scene.mcap'
    recorded = read_messages(path, {topics.JOINT_STATES.resolved(), topics.PLAN_REQUEST.resolved()})
    with Probe('replayer_probe') as probe:
        states = raw_collector(probe, '/replayed/joint_states', topics.JOINT_STATES.msg_class, topics.reliable(1000))
        requests = raw_collector(probe, topics.PLAN_REQUEST.resolved(), topics.PLAN_REQUEST.msg_class, topics.reliable(100))
        others = probe.subscribe(topics.PLAN_STATUS)
        proc = start_node('snake_msgs_bridge', 'replayer', params={
            'file': str(path), 'wait_for_subscribers': 20.0,
            'topics': f"['{topics.JOINT_STATES.resolved()}', '{topics.PLAN_REQUEST.resolved()}']"},
            remaps={topics.JOINT_STATES.resolved(): '/replayed/joint_states'})
        n_states = sum(m.topic == topics.JOINT_STATES.resolved() for m in recorded)
        n_requests = len(recorded) - n_states
        assert probe.spin_until(lambda: len(states) == n_states and len(requests) == n_requests, 60.0), \
            (len(states), len(requests), proc.output())
        assert probe.spin_until(lambda: not proc.alive(), 20.0)
        assert proc.stop() == 0
        assert not others                                    # filtered out
    # byte for byte, in order
    assert [d for d, _ in states] == [m.data for m in recorded if m.topic == topics.JOINT_STATES.resolved()]
    assert [d for d, _ in requests] == [m.data for m in recorded if m.topic == topics.PLAN_REQUEST.resolved()]
    # timing: receive times against the recorded log times, less their median offset (latency)
    received = np.array(sorted(t for _, t in states + requests), dtype=np.int64)
    offset = received - np.array([m.log_time_ns for m in recorded], dtype=np.int64)
    error_ms = np.abs(offset - np.median(offset)) / 1e6
    # the strict 5 ms is measured by bench/recorder.py; here a bound a loaded 2-core machine meets
    assert np.median(error_ms) <= 5.0 and np.mean(error_ms <= 10.0) >= 0.7, error_ms


def test_replayer_loops_until_interrupted(start_node, tmp_path):
    path = DATA / 'ik_queries.mcap'
    n = len(read_messages(path, {topics.IK_REQUEST.resolved()}))
    with Probe('replayer_loop_probe') as probe:
        requests = probe.subscribe(topics.IK_REQUEST)
        proc = start_node('snake_msgs_bridge', 'replayer', params={
            'file': str(path), 'loop': True, 'rate': 4.0, 'wait_for_subscribers': 20.0,
            'topics': f"['{topics.IK_REQUEST.resolved()}']"})
        assert probe.spin_until(lambda: len(requests) >= 2 * n + 1, 60.0), (len(requests), proc.output())
        assert proc.alive()
    assert proc.stop() == 0                                 # SIGINT: clean exit
    stamps = [r.header.stamp.nanosec for r in requests]
    assert stamps[n:2 * n] == stamps[:n]                    # the second pass repeats the first


def test_replayer_refuses_a_missing_file(start_node, tmp_path):
    proc = start_node('snake_msgs_bridge', 'replayer', params={'file': str(tmp_path / 'nothing.mcap')})
    assert proc.proc.wait(30) == 2
    assert 'cannot replay (not_found): no bag at' in proc.log_path.read_text()


def test_rosbags_convert_reads_a_bag_folder(tmp_path):
    bag = tmp_path / 'bag'
    writer = RecordingWriter(bag)
    recorded = read_messages(DATA / 'ik_queries.mcap')
    for m in recorded:
        writer.add_topic(m.topic, m.type_name, {'history': 'keep_last', 'depth': 100, 'reliability': 'reliable',
                                                'durability': 'volatile'})
        writer.write(m.topic, m.data, m.log_time_ns, m.publish_time_ns)
    writer.finish()
    out = tmp_path / 'converted.bag'        # rosbag1: a different container and serialisation
    convert = Path(os.environ.get('VIRTUAL_ENV', '')) / 'bin' / 'rosbags-convert'
    exe = str(convert) if convert.exists() else 'rosbags-convert'
    result = subprocess.run([exe, '--src', str(bag), '--dst', str(out)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    with AnyReader([out]) as reader:
        got = [(c.topic, reader.deserialize(raw, c.msgtype)) for c, _, raw in reader.messages()]
    assert len(got) == len(recorded)
    ik = [msg for topic, msg in got if topic == topics.IK_REQUEST.resolved()]
    assert ik[0].header.stamp.nanosec == 0 and ik[0].point.x == pytest.approx(0.190 + np.sqrt(0.001))
