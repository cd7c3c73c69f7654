"""
ReplayerNode in process.

Original timing (from receive stamps), rate factor, topic filter, remapping, transient_local
republishing, /clock, bad input; each for our MCAP recording, a rosbags-written sqlite3 bag folder
and a ROS 1 bag of the same messages.
"""
from geometry_msgs.msg import PointStamped
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rosbags.typesys import get_typestore, Stores
from snake_msgs_bridge import topics
from snake_msgs_bridge.recording import RecordingError, RecordingWriter
from snake_msgs_bridge.replayer import ReplayerNode
from snake_msgs_bridge.testing.probe import Probe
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
        header=T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=3, nanosec=k),
                                        frame_id='base_link'),
        point=T['geometry_msgs/msg/Point'](x=float(k), y=0.0, z=0.0))
    return bytes(STORE.serialize_cdr(msg, 'geometry_msgs/msg/PointStamped'))


SITE = '/site/name'      # not a stack topic: republished with the QoS it was recorded with
ROS1_STORE = get_typestore(Stores.ROS1_NOETIC)


def recorded_messages():
    """(topic, type, log time ns, fields) of the test recording, before serialisation."""
    description = topics.ROBOT_DESCRIPTION.resolved()
    out = [(description, 'std_msgs/msg/String', T0 - 1_000_000, '<robot/>'),
           (SITE, 'std_msgs/msg/String', T0 - 500_000, 'lab 3')]
    t = T0
    for k, gap in enumerate([0] + GAPS_NS):
        t += gap
        out.append((topics.TIP.resolved(), 'geometry_msgs/msg/PointStamped', t, k))
    out.append((topics.IK_REQUEST.resolved(), 'geometry_msgs/msg/PointStamped', t + 1_000_000, 99))
    return out


def ros1_bytes(type_name, value):
    T = ROS1_STORE.types
    if type_name == 'std_msgs/msg/String':
        msg = T[type_name](data=value)
    else:
        stamp = T['builtin_interfaces/msg/Time'](sec=3, nanosec=value)
        header = T['std_msgs/msg/Header'](seq=value, stamp=stamp, frame_id='base_link')
        point = T['geometry_msgs/msg/Point'](x=float(value), y=0.0, z=0.0)
        msg = T[type_name](header=header, point=point)
    return bytes(ROS1_STORE.serialize_ros1(msg, type_name))


def cdr_bytes(type_name, value):
    if type_name == 'std_msgs/msg/String':
        return bytes(STORE.serialize_cdr(STORE.types[type_name](data=value), type_name))
    return point_cdr(value)


@pytest.fixture(params=['ours', 'rosbags_sqlite3', 'ros1'])
def recording(tmp_path, request):
    """
    Return our MCAP recording's messages as a rosbags sqlite3 bag and as a ROS 1 bag.

    Return the same messages as our MCAP recording, as a rosbags-written sqlite3 bag folder and as
    a ROS 1 bag (latched topics latched): every replayer feature must work for each.
    """
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                    QosTime)
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin, Writer
    latched = {topics.ROBOT_DESCRIPTION.resolved(), SITE}
    messages = recorded_messages()
    if request.param == 'ours':
        path = tmp_path / 'run.mcap'
        writer = RecordingWriter(path)
        for topic, type_name, _, _ in messages:
            writer.add_topic(topic, type_name, LATCHED if topic in latched else QOS)
        for topic, type_name, t, value in messages:
            writer.write(topic, cdr_bytes(type_name, value), t)
        writer.finish()
        return path
    if request.param == 'rosbags_sqlite3':
        path = tmp_path / 'run_db3'
        zero = QosTime(0, 0)

        def qos(topic):
            on = topic in latched
            durability = QosDurability.TRANSIENT_LOCAL if on else QosDurability.VOLATILE
            return [Qos(QosHistory.KEEP_LAST, 1 if on else 10, QosReliability.RELIABLE, durability,
                        zero, zero, QosLiveliness.AUTOMATIC, zero, False)]
        with Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
            conns = {}
            for topic, type_name, t, value in messages:
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, type_name, typestore=STORE,
                                                         offered_qos_profiles=qos(topic))
                writer.write(conns[topic], t, cdr_bytes(type_name, value))
        return path
    path = tmp_path / 'run.bag'
    with Writer1(path) as writer:
        conns = {}
        for topic, type_name, t, value in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, type_name, typestore=ROS1_STORE,
                                                     latching=int(topic in latched))
            writer.write(conns[topic], t, ros1_bytes(type_name, value))
    return path


def replayer(probe, path, *params, cli_args=None):
    overrides = [Parameter('file', Parameter.Type.STRING, str(path)),
                 Parameter('wait_for_subscribers', Parameter.Type.DOUBLE, 10.0), *params]
    node = ReplayerNode(context=probe.context, parameter_overrides=overrides, cli_args=cli_args)
    probe.add_node(node)
    return node


def collect(probe, topic_name, msg_class=PointStamped, qos=None):
    box = []
    probe.node.create_subscription(msg_class, topic_name, lambda m,
                                   info: box.append((m, info['received_timestamp'])),
                                   qos or topics.TIP.qos)
    return box


@pytest.mark.parametrize('rate', [1.0, 2.0])
def test_original_timing_scaled_by_rate(recording, rate):
    with Probe('replay_timing_probe') as probe:
        tips = collect(probe, topics.TIP.resolved())
        node = replayer(probe, recording, Parameter('rate', Parameter.Type.DOUBLE, rate),
                        Parameter('topics', Parameter.Type.STRING_ARRAY, [topics.TIP.resolved()]))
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
        requests = collect(probe, topics.IK_REQUEST.resolved())
        node = replayer(probe, recording, Parameter('rate', Parameter.Type.DOUBLE, 0.0),
                        Parameter('topics', Parameter.Type.STRING_ARRAY,
                                  [topics.TIP.resolved(), topics.ROBOT_DESCRIPTION.resolved()]),
                        cli_args=['--ros-args', '-r', f'{topics.TIP.resolved()}:=/old/tip'])
        node.play(probe.executor)
        assert probe.spin_until(lambda: len(moved) == len(GAPS_NS) + 1, timeout=10.0)
        # a subscriber that arrives after the replay still gets the transient_local message
        late = collect(probe, topics.ROBOT_DESCRIPTION.resolved(), String,
                       topics.ROBOT_DESCRIPTION.qos)
        assert probe.spin_until(lambda: late, timeout=10.0)
        probe.spin_for(0.2)
        node.destroy_node()
    assert late[0][0].data == '<robot/>' and not requests
    assert [m.header.stamp.nanosec for m, _ in moved] == list(range(len(GAPS_NS) + 1))


def test_bad_input_is_refused(recording, tmp_path):
    with Probe('replay_bad_probe') as probe:
        with pytest.raises(RecordingError):
            replayer(probe, tmp_path / 'missing.mcap')
        with pytest.raises(ValueError, match='not in'):
            replayer(probe, recording, Parameter('topics', Parameter.Type.STRING_ARRAY, ['/nope']))
        with pytest.raises(ValueError, match='file is empty'):
            ReplayerNode(context=probe.context)


def test_clock_publishes_the_recorded_time(recording):
    """
    --clock publishes the recorded time at the playback's pace.

    --clock: /clock starts at the first replayed message's log time, never goes back, stays
    within the recording and advances at `rate` times the playback's pace.
    """
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    rate = 2.0
    with Probe('replay_clock_probe') as probe:
        clocks = []
        probe.node.create_subscription(
            Clock, '/clock',
            lambda m, info: clocks.append((m.clock.sec * 10**9 + m.clock.nanosec,
                                           info['received_timestamp'])),
            QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT))
        collect(probe, topics.TIP.resolved())        # a subscriber, so the replay starts at once
        node = replayer(probe, recording, Parameter('rate', Parameter.Type.DOUBLE, rate),
                        Parameter('clock', Parameter.Type.DOUBLE, 200.0),
                        Parameter('topics', Parameter.Type.STRING_ARRAY, [topics.TIP.resolved()]))
        assert node.play(probe.executor) == len(GAPS_NS) + 1
        probe.spin_for(0.2)
        node.destroy_node()
    times = np.array([c for c, _ in clocks], dtype=np.int64)
    wall = np.array([w for _, w in clocks], dtype=np.int64)
    end = T0 + sum(GAPS_NS)
    assert len(times) > 20 and times[0] == T0                   # 72 due (0.36 s at 200 Hz)
    assert np.all(np.diff(times) >= 0) and times[-1] == end       # ends at the last message
    pace = (times[-1] - times[0]) / (wall[-1] - wall[0])       # recorded ns per playback ns
    # never faster than `rate`; slower only when a loaded machine makes the playback late (the
    # clock then waits at the next message's time)
    assert 0.5 * rate <= pace <= 1.1 * rate, pace


def test_recorded_clock_never_runs_ahead_of_the_next_message():
    from snake_msgs_bridge.replayer import RecordedClock
    clock = RecordedClock(1_000, rate=2.0)
    assert clock.time_ns(0, 1_000) == 1_000
    assert clock.time_ns(100, 5_000) == 1_200          # 2 x the playback time
    assert clock.time_ns(10_000, 5_000) == 5_000       # held at the next message
    clock.played(5_000, 10_000)
    assert clock.time_ns(10_050, None) == 5_100        # after the last message: runs on
    assert clock.time_ns(10_050, 1_000) == 5_100       # a loop's next pass starts earlier


def test_recorded_latched_topic_is_republished_transient_local(recording):
    """
    A topic outside the stack keeps the durability it was recorded with.

    A topic outside the stack keeps the durability it was recorded with (rosbag2 QoS, ROS 1
    latching): a subscriber that comes after the replay still gets it.
    """
    with Probe('replay_site_probe') as probe:
        node = replayer(probe, recording, Parameter('rate', Parameter.Type.DOUBLE, 0.0),
                        Parameter('topics', Parameter.Type.STRING_ARRAY, [SITE]))
        assert node.play(probe.executor) == 1
        late = collect(probe, SITE, String, topics.latched())
        assert probe.spin_until(lambda: late, timeout=10.0)
        node.destroy_node()
    assert late[0][0].data == 'lab 3'


@pytest.mark.parametrize('declared', [(), ('/x',)])
@pytest.mark.parametrize('loop', [False, True])
def test_a_recording_without_messages_is_said_and_ends(tmp_path, capfd, declared, loop):
    """An empty recording (topics declared or none): a WARN names it, play ends at once."""
    path = tmp_path / 'empty.mcap'
    writer = RecordingWriter(path)
    for topic in declared:
        writer.add_topic(topic, 'std_msgs/msg/String', QOS)
    writer.finish()
    with Probe('replay_empty_probe') as probe:
        node = replayer(probe, path, Parameter('loop', Parameter.Type.BOOL, loop))
        assert node.play(probe.executor) == 0
    err = capfd.readouterr().err
    assert f'{path} holds no messages: nothing to replay' in err, err
