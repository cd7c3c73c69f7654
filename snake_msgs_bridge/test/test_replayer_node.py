"""ReplayerNode in process: original timing (from receive stamps), rate factor, topic filter,
remapping, transient_local republishing, bad input."""
import numpy as np
import pytest
from geometry_msgs.msg import PointStamped
from rclpy.parameter import Parameter
from rosbags.typesys import Stores, get_typestore
from snake_msgs_bridge import topics
from snake_msgs_bridge.probe import Probe
from snake_msgs_bridge.recording import RecordingError, RecordingWriter
from snake_msgs_bridge.replayer import ReplayerNode
from std_msgs.msg import String

STORE = get_typestore(Stores.ROS2_JAZZY)
QOS = {'history': 'keep_last', 'depth': 10, 'reliability': 'reliable', 'durability': 'volatile'}
LATCHED = {**QOS, 'depth': 1, 'durability': 'transient_local'}
# irregular gaps (ns) of 5..60 ms
GAPS_NS = [int(g * 1e6) for g in (5, 20, 60, 7, 33, 12, 45, 5, 25, 50, 9, 30, 15, 40, 6) * 2]
T0 = 1_700_000_000_000_000_000


def point_cdr(k):
    T = STORE.types
    msg = T['geometry_msgs/msg/PointStamped'](
        header=T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=3, nanosec=k), frame_id='base_link'),
        point=T['geometry_msgs/msg/Point'](x=float(k), y=0.0, z=0.0))
    return bytes(STORE.serialize_cdr(msg, 'geometry_msgs/msg/PointStamped'))


@pytest.fixture
def recording(tmp_path):
    path = tmp_path / 'run.mcap'
    writer = RecordingWriter(path)
    writer.add_topic(topics.ROBOT_DESCRIPTION.name, 'std_msgs/msg/String', LATCHED)
    writer.add_topic(topics.TIP.name, 'geometry_msgs/msg/PointStamped', QOS)
    writer.add_topic(topics.IK_REQUEST.name, 'geometry_msgs/msg/PointStamped', QOS)
    writer.write(topics.ROBOT_DESCRIPTION.name,
                 bytes(STORE.serialize_cdr(STORE.types['std_msgs/msg/String'](data='<robot/>'), 'std_msgs/msg/String')),
                 T0 - 1_000_000)
    t = T0
    for k, gap in enumerate([0] + GAPS_NS):
        t += gap
        writer.write(topics.TIP.name, point_cdr(k), t)
    writer.write(topics.IK_REQUEST.name, point_cdr(99), t + 1_000_000)
    writer.finish()
    return path


def replayer(probe, path, *params, cli_args=None):
    overrides = [Parameter('file', Parameter.Type.STRING, str(path)),
                 Parameter('wait_for_subscribers', Parameter.Type.DOUBLE, 10.0), *params]
    node = ReplayerNode(context=probe.context, parameter_overrides=overrides, cli_args=cli_args)
    probe.add_node(node)
    return node


def collect(probe, topic_name, msg_class=PointStamped, qos=None):
    box = []
    probe.node.create_subscription(msg_class, topic_name, lambda m, info: box.append((m, info['received_timestamp'])),
                                   qos or topics.TIP.qos)
    return box


@pytest.mark.parametrize('rate', [1.0, 2.0])
def test_original_timing_scaled_by_rate(recording, rate):
    with Probe('replay_timing_probe') as probe:
        tips = collect(probe, topics.TIP.name)
        node = replayer(probe, recording, Parameter('rate', Parameter.Type.DOUBLE, rate),
                        Parameter('topics', Parameter.Type.STRING_ARRAY, [topics.TIP.name]))
        assert node.play(probe.executor) == len(GAPS_NS) + 1
        assert probe.spin_until(lambda: len(tips) == len(GAPS_NS) + 1, timeout=10.0)
        node.destroy_node()
    assert [m.point.x for m, _ in tips] == list(range(len(GAPS_NS) + 1))
    received = np.array([t for _, t in tips], dtype=np.int64)
    offset = received - np.cumsum([0] + GAPS_NS) / rate      # less the median offset (latency)
    error_ms = np.abs(offset - np.median(offset)) / 1e6
    # the strict 5 ms figure is measured by bench/recorder.py; this bound survives a loaded machine
    # (a stall of the loaded machine may delay a few; most must be on time)
    assert np.median(error_ms) <= 5.0 and np.mean(error_ms <= 10.0) >= 0.7, error_ms


def test_filter_remap_and_latched_republish(recording):
    with Probe('replay_filter_probe') as probe:
        moved = collect(probe, '/old/tip', qos=topics.reliable(100))   # deep enough for the burst
        requests = collect(probe, topics.IK_REQUEST.name)
        node = replayer(probe, recording, Parameter('rate', Parameter.Type.DOUBLE, 0.0),
                        Parameter('topics', Parameter.Type.STRING_ARRAY,
                                  [topics.TIP.name, topics.ROBOT_DESCRIPTION.name]),
                        cli_args=['--ros-args', '-r', f'{topics.TIP.name}:=/old/tip'])
        node.play(probe.executor)
        assert probe.spin_until(lambda: len(moved) == len(GAPS_NS) + 1, timeout=10.0)
        # a subscriber that arrives after the replay still gets the transient_local message
        late = collect(probe, topics.ROBOT_DESCRIPTION.name, String, topics.ROBOT_DESCRIPTION.qos)
        assert probe.spin_until(lambda: late, timeout=10.0)
        probe.spin_for(0.2)
        node.destroy_node()
    assert late[0][0].data == '<robot/>' and not requests
    assert [time_ns for time_ns in (m.header.stamp.nanosec for m, _ in moved)] == list(range(len(GAPS_NS) + 1))


def test_bad_input_is_refused(recording, tmp_path):
    with Probe('replay_bad_probe') as probe:
        with pytest.raises(RecordingError):
            replayer(probe, tmp_path / 'missing.mcap')
        with pytest.raises(ValueError, match='not in'):
            replayer(probe, recording, Parameter('topics', Parameter.Type.STRING_ARRAY, ['/nope']))
        with pytest.raises(ValueError, match='file is empty'):
            ReplayerNode(context=probe.context)
