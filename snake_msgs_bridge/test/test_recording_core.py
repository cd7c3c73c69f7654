"""
recording core without rclpy.

Message definitions, writer/reader round trip (checked with rosbags and mcap_ros2, not our reader
alone), bag metadata, replay schedule, bad input.
"""
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
from snake_msgs_bridge import topics
from snake_msgs_bridge.recording import (mcap_path, message_definition, read_messages, read_topics,
                                         RecordedMessage, RecordingError, RecordingWriter, recover,
                                         ReplaySchedule, SEPARATOR, summarize)
import yaml

STORE = get_typestore(Stores.ROS2_JAZZY)
LATCHED = {'history': 'keep_last', 'depth': 1, 'reliability': 'reliable',
           'durability': 'transient_local'}
RELIABLE = {'history': 'keep_last', 'depth': 10, 'reliability': 'reliable',
            'durability': 'volatile'}


def cdr(type_name, **fields):
    """CDR bytes made by rosbags (an encoder independent of rclpy and of our code)."""
    return bytes(STORE.serialize_cdr(STORE.types[type_name](**fields), type_name))


def string_msg(text):
    return cdr('std_msgs/msg/String', data=text)


def point_msg(k):
    Header, Time, Point = (STORE.types[t] for t in (
        'std_msgs/msg/Header', 'builtin_interfaces/msg/Time', 'geometry_msgs/msg/Point'))
    return cdr('geometry_msgs/msg/PointStamped', header=Header(stamp=Time(sec=1, nanosec=k),
                                                               frame_id='base_link'),
               point=Point(x=0.1 * k, y=0.0, z=-0.5))


@pytest.mark.parametrize('topic', topics.ALL_TOPICS + (topics.TELEOP_CMD_VEL_STAMPED,),
                         ids=lambda t: t.type_name)
def test_definitions_of_every_topic_parse_like_rosbags_own(topic):
    text = message_definition(topic.type_name)
    # every block parses with rosbags' .msg parser, and each dependency appears once
    blocks = text.split(SEPARATOR + '\n')
    names = [topic.type_name] + [b.split('\n', 1)[0].removeprefix('MSG: ') for b in blocks[1:]]
    assert len(names) == len(set(names))
    types = {}
    for name, block in zip(names, [blocks[0]] + [b.split('\n', 1)[1] for b in blocks[1:]]):
        types.update(get_types_from_msg(block, name if '/msg/' in name
                                        else name.replace('/', '/msg/')))
    ours = {k: tuple(f[0] for f in v[1]) for k, v in types.items()}
    ref = STORE.generate_msgdef(topic.type_name, ros_version=2)[0]
    assert ours[topic.type_name] == tuple(f[0] for f in STORE.fielddefs[topic.type_name][1])
    assert ref.count(SEPARATOR) == text.count(SEPARATOR)


def test_definition_lists_dependencies_depth_first():
    text = message_definition('sensor_msgs/msg/JointState')
    assert text.startswith('# This is a message that holds data')
    assert [line for line in text.splitlines() if line.startswith('MSG: ')] == \
        ['MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']


def test_unknown_type_is_reported():
    with pytest.raises(RecordingError) as e:
        message_definition('sensor_msgs/msg/NoSuchThing')
    assert e.value.reason == 'unknown_type'
    with pytest.raises(RecordingError) as e:
        message_definition('not a type')
    assert e.value.reason == 'bad_type'


@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
def test_bag_folder_round_trip_readable_by_rosbags_and_mcap_ros2(tmp_path, compression):
    bag = tmp_path / 'bag'
    writer = RecordingWriter(bag, compression=compression, chunk_size=1024)
    writer.add_topic('/robot_description', 'std_msgs/msg/String', LATCHED)
    writer.add_topic('/snake/tip', 'geometry_msgs/msg/PointStamped', RELIABLE)
    writer.write('/robot_description', string_msg('<robot/>'), 1_000, 900)
    for k in range(200):
        writer.write('/snake/tip', point_msg(k), 2_000 + 10 * k)
    summary = writer.finish()
    assert summary.counts == {'/robot_description': 1, '/snake/tip': 200}
    assert (summary.start_ns, summary.end_ns) == (1_000, 2_000 + 10 * 199)
    assert writer.finish() is summary          # idempotent

    with AnyReader([bag]) as reader:
        got = [(c.topic, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]
        qos = {c.topic: c.ext.offered_qos_profiles[0] for c in reader.connections}
    assert got[0][0] == '/robot_description' and got[0][2].data == '<robot/>'
    assert [g[2].point.x for g in got[1:]] == [0.1 * k for k in range(200)]
    assert [g[1] for g in got[1:]] == [2_000 + 10 * k for k in range(200)]
    assert qos['/robot_description'].durability.name == 'TRANSIENT_LOCAL'
    with open(mcap_path(bag), 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = [(c.topic, m.publish_time, d) for _, c, m, d in reader.iter_decoded_messages()]
        chunks = {ci.compression for ci in reader.get_summary().chunk_indexes}
    assert decoded[0][1] == 900 and decoded[5][2].header.stamp.nanosec == 4
    assert (chunks == {'' if compression == 'none' else compression}
            and len(reader.get_summary().chunk_indexes) > 1)

    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['storage_identifier'] == 'mcap' and meta['relative_file_paths'] == ['bag_0.mcap']
    assert meta['message_count'] == 201 and meta['duration']['nanoseconds'] == 2_000 + 1990 - 1_000
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert counts == summary.counts

    assert read_topics(bag)['/robot_description'].qos == LATCHED
    assert summarize(bag).counts == summary.counts
    msgs = read_messages(bag, {'/snake/tip'})
    assert len(msgs) == 200 and msgs[3].data == point_msg(3)


def test_single_file_and_bad_uses(tmp_path):
    path = tmp_path / 'one.mcap'
    writer = RecordingWriter(path)
    assert writer.file_path == path
    with pytest.raises(RecordingError) as e:
        writer.write('/nowhere', b'', 0)
    assert e.value.reason == 'unknown_topic'
    writer.add_topic('/x', 'std_msgs/msg/String', RELIABLE)
    with pytest.raises(RecordingError) as e:
        writer.add_topic('/x', 'std_msgs/msg/Bool', RELIABLE)
    assert e.value.reason == 'type_conflict'
    with pytest.raises(RecordingError) as e:
        writer.add_topic('/y', 'std_msgs/msg/String', {'depth': 1})
    assert e.value.reason == 'bad_qos'
    writer.finish()
    assert not (tmp_path / 'metadata.yaml').exists()
    with pytest.raises(RecordingError) as e:
        RecordingWriter(path)
    assert e.value.reason == 'exists'
    with pytest.raises(RecordingError) as e:
        RecordingWriter(tmp_path / 'z.mcap', compression='gzip')
    assert e.value.reason == 'bad_compression'
    with pytest.raises(RecordingError) as e:
        read_topics(tmp_path / 'missing')
    assert e.value.reason == 'not_found'


def test_unfinished_file_is_reported(tmp_path):
    writer = RecordingWriter(tmp_path / 'open.mcap')
    writer.add_topic('/x', 'std_msgs/msg/String', RELIABLE)
    writer.write('/x', string_msg('a'), 5)
    writer._stream.flush()
    with pytest.raises(RecordingError) as e:
        summarize(tmp_path / 'open.mcap')
    assert e.value.reason == 'no_summary'
    writer.finish()


class _InterruptIn:
    """
    A trace function raising KeyboardInterrupt when `function` of mcap's writer is next entered.

    What Python's default SIGINT handling does at a random line of a write.
    """

    def __init__(self, function: str, skip: int = 0):
        self.function, self.skip = function, skip

    def __call__(self, frame, event, arg):
        code = frame.f_code
        if event == 'call' and code.co_name == self.function and 'mcap' in code.co_filename:
            if self.skip == 0:
                sys.settrace(None)
                raise KeyboardInterrupt
            self.skip -= 1
        return None


def _interrupted_write(writer, function, skip=0):
    sys.settrace(_InterruptIn(function, skip))
    try:
        writer.write('/snake/tip', point_msg(999), 10 ** 9)
    finally:
        sys.settrace(None)


def _tip_messages(path):
    with AnyReader([path], default_typestore=STORE) as reader:
        return [reader.deserialize(raw, c.msgtype).header.stamp.nanosec
                for c, _, raw in reader.messages()]


@pytest.mark.parametrize('function, skip',
                         [('finish_record', 0), ('write', 3), ('add_message', 0)],
                         ids=['before_length_patch', 'mid_fields', 'chunk_builder_entry'])
def test_finish_after_a_write_interrupted_mid_record_keeps_every_whole_message(
        tmp_path, function, skip):
    """
    A write interrupted mid-record leaves a finished file with every whole message.

    The corruption found in issue 11 (a Message record left with length 0 inside the last chunk)
    cannot come out of finish(): the interrupted message is left out, the rest kept.
    """
    bag = tmp_path / 'bag'
    writer = RecordingWriter(bag, chunk_size=2048)
    writer.add_topic('/snake/tip', 'geometry_msgs/msg/PointStamped', RELIABLE)
    for k in range(300):                    # several chunks on disk, one open
        writer.write('/snake/tip', point_msg(k), 1_000 + k)
    with pytest.raises(KeyboardInterrupt):
        _interrupted_write(writer, function, skip)
    assert writer.damaged
    with pytest.raises(RecordingError) as e:
        writer.write('/snake/tip', point_msg(1000), 2_000)
    assert e.value.reason == 'damaged'
    summary = writer.finish()
    assert summary.counts == {'/snake/tip': 300} and writer.finish() is summary
    assert _tip_messages(bag) == list(range(300))
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == 300 and not list(bag.glob('*.damaged'))


def test_finish_after_an_interrupted_add_topic_keeps_the_other_topics(tmp_path):
    path = tmp_path / 'topics.mcap'
    writer = RecordingWriter(path, chunk_size=2048)
    writer.add_topic('/snake/tip', 'geometry_msgs/msg/PointStamped', RELIABLE)
    for k in range(100):
        writer.write('/snake/tip', point_msg(k), 1_000 + k)
    sys.settrace(_InterruptIn('register_channel'))
    try:
        with pytest.raises(KeyboardInterrupt):
            writer.add_topic('/robot_description', 'std_msgs/msg/String', LATCHED)
    finally:
        sys.settrace(None)
    assert writer.damaged
    assert writer.finish().counts == {'/snake/tip': 100}
    assert _tip_messages(path) == list(range(100))


@pytest.mark.partial_recordings
def test_the_same_interruption_corrupts_a_plain_mcap_writer(tmp_path):
    """
    Control.

    Closing the chunk around the half-built record (what finish() did before) gives a file rosbags
    refuses, so the test above can fail.
    """
    from mcap.writer import Writer
    with open(tmp_path / 'plain.mcap', 'wb') as f:
        writer = Writer(f)
        writer.start(profile='ros2')
        schema = writer.register_schema('std_msgs/msg/String', 'ros2msg', b'string data\n')
        channel = writer.register_channel('/s', 'cdr', schema, {'offered_qos_profiles': ''})
        writer.add_message(channel, 1, string_msg('a'), 1)
        sys.settrace(_InterruptIn('finish_record'))
        try:
            with pytest.raises(KeyboardInterrupt):
                writer.add_message(channel, 2, string_msg('b'), 2)
        finally:
            sys.settrace(None)
        writer.finish()
    with pytest.raises(Exception):
        with AnyReader([tmp_path / 'plain.mcap'], default_typestore=STORE) as reader:
            list(reader.messages())


@pytest.mark.partial_recordings
def test_recover_keeps_the_complete_chunks_of_a_killed_recording(tmp_path):
    """
    What a recorder killed with SIGKILL leaves is what reached the disk.

    The complete chunks, no summary. recover() turns it into a finished recording of those
    messages.
    """
    writer = RecordingWriter(tmp_path / 'live.mcap', chunk_size=4096)
    rihs = STORE.hash_rihs01('geometry_msgs/msg/PointStamped')  # rosbags checks it on reading
    writer.add_topic('/snake/tip', 'geometry_msgs/msg/PointStamped', RELIABLE, rihs)
    for k in range(500):
        writer.write('/snake/tip', point_msg(k), 1_000 + k)
    killed = tmp_path / 'killed.mcap'
    killed.write_bytes((tmp_path / 'live.mcap').read_bytes())    # the bytes on disk right now
    with pytest.raises(RecordingError):
        summarize(killed)
    summary = recover(killed, tmp_path / 'recovered')
    kept = _tip_messages(tmp_path / 'recovered')
    assert 300 < len(kept) < 500 and kept == list(range(len(kept)))   # a prefix, all whole
    assert summary.counts == {'/snake/tip': len(kept)}
    assert read_topics(tmp_path / 'recovered')['/snake/tip'].type_hash == rihs
    assert read_topics(tmp_path / 'recovered')['/snake/tip'].qos == RELIABLE
    writer.finish()


def test_type_hash_is_stored_as_rosbag2_does(tmp_path):
    bag = tmp_path / 'hashed'
    writer = RecordingWriter(bag)
    rihs = STORE.hash_rihs01('std_msgs/msg/String')     # rosbags' own computation
    writer.add_topic('/robot_description', 'std_msgs/msg/String', LATCHED, rihs)
    writer.finish()
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['topics_with_message_count'][0]['topic_metadata']['type_description_hash'] == rihs
    with open(mcap_path(bag), 'rb') as f:
        channel, = make_reader(f).get_summary().channels.values()
    assert channel.metadata['topic_type_hash'] == rihs


def _messages(times):
    return [RecordedMessage('/t', 'std_msgs/msg/String', t, t, b'') for t in times]


def test_schedule_keeps_spacing_scaled_by_rate():
    times = [1_000, 1_500, 4_000, 4_000, 9_000]
    for rate in (1.0, 2.0, 0.5):
        schedule = ReplaySchedule(_messages(times), rate=rate)
        due = []
        while not schedule.done:
            t = schedule.due_time_ns()
            due += [t] * len(schedule.pop_due(t))
        np.testing.assert_allclose(due, [(t - 1_000) / rate for t in times], atol=1)
    schedule = ReplaySchedule(_messages(times), rate=1.0)
    assert schedule.pop_due(2_999) == _messages(times)[:2] and schedule.due_time_ns() == 3_000


def test_schedule_fast_and_loop():
    fast = ReplaySchedule(_messages([5, 9, 20]), rate=0.0)
    assert fast.due_time_ns() == 0 and len(fast.pop_due(0)) == 3 and fast.done
    loop = ReplaySchedule(_messages([0, 10, 20]), rate=1.0, loop=True)
    # each pass lasts span + mean gap = 30 ns: due at 0, 10, 20, 30, 40, 50, 60
    assert len(loop.pop_due(65)) == 3                  # one pass per call
    got = []
    while batch := loop.pop_due(65):
        got += batch
    assert len(got) == 4 and not loop.done and loop.due_time_ns() == 70
    assert ReplaySchedule([], rate=1.0).done
    with pytest.raises(RecordingError):
        ReplaySchedule(_messages([0]), rate=-1.0)
    with pytest.raises(RecordingError):
        ReplaySchedule(_messages([0]), rate=float('nan'))


@pytest.mark.parametrize('times', [[7], [7, 7, 7, 7, 7]], ids=['one_message', 'one_log_time'])
def test_a_loop_over_a_recording_without_a_span_repeats_once_a_second(times):
    """Its period was 0: pop_due looped for ever, memory growing (found driving the replayer)."""
    loop = ReplaySchedule(_messages(times), rate=1.0, loop=True)
    n = len(times)
    assert len(loop.pop_due(0)) == n and loop.due_time_ns() == 1_000_000_000
    got = []
    while batch := loop.pop_due(3_500_000_000):
        got += batch
    assert len(got) == 3 * n and loop.due_time_ns() == 4_000_000_000
