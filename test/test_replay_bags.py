"""Bags a ROS user has, replayed: written by rosbags' own writers (not ours), in sqlite3 and
mcap storage, split in two files, zstd compressed (file and message), rosbag2 metadata
versions 4-9 and a ROS 1 .bag; each is replayed by the `replayer` executable into a fresh
ik_node and must get every request answered exactly as the replay of our own recording of
the same requests. Bad bags exit 2 with their reason and no traceback. An old bag's
/joint_states and plan request, replayed with --clock into a sim-time planner_node, plan as
live (no stale_joint_states) and the planner streams in recorded time.

The messages are serialised by rosbags' typestores (Jazzy CDR, Noetic ROS 1), so neither our
writer nor rclpy's serialisation decides what the bags hold."""

import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from snake_msgs_bridge.testing.probe import Probe
from snake_msgs_bridge.testing.replay import diff_messages
import yaml
from rclpy.parameter import Parameter
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from snake_description.paths import paper_circle
from snake_kinematics.ik_node import IkNode
from snake_msgs_bridge import topics
from snake_msgs_bridge.bags import BagError, read_bag
from snake_msgs_bridge.diagnostics import status_values
from snake_msgs_bridge.recording import RecordingWriter
from snake_msgs_bridge.stamps import time_to_ns
from snake_planner.obstacle_node import ObstacleNode
from snake_planner.planner_node import PlannerNode

pytestmark = pytest.mark.system

ROS2 = get_typestore(Stores.ROS2_JAZZY)
ROS1 = get_typestore(Stores.ROS1_NOETIC)
POINT_STAMPED = 'geometry_msgs/msg/PointStamped'
LOG0 = 1_765_000_000_000_000_000  # log time of the first request (ns since the epoch)
SPACING = 20_000_000  # 20 ms between requests
STAMP0 = 2_000_000_000_000  # request k is stamped STAMP0 + k ns (its identity)
N = 50
RELIABLE = {
    'history': 'keep_last',
    'depth': 100,
    'reliability': 'reliable',
    'durability': 'volatile',
}


def ik_points():
    """(x, y, z, frame) of the 50 requests: the paper circle, then bad input."""
    good = [(*p, topics.BASE_FRAME) for p in paper_circle(N - 4)]
    return good + [
        (float('nan'), 0.0, 0.1, topics.BASE_FRAME),
        (0.19, 0.02, 0.13, 'world'),
        (1.0, 1.0, 1.0, topics.BASE_FRAME),
        (0.2, float('inf'), 0.1, topics.BASE_FRAME),
    ]


def ros2_requests():
    """(log time ns, Jazzy CDR bytes) of the requests, serialised by rosbags."""
    T = ROS2.types
    out = []
    for k, (x, y, z, frame) in enumerate(ik_points()):
        stamp = STAMP0 + k
        msg = T[POINT_STAMPED](
            T['std_msgs/msg/Header'](
                T['builtin_interfaces/msg/Time'](*divmod(stamp, 10**9)), frame
            ),
            T['geometry_msgs/msg/Point'](x, y, z),
        )
        out.append((LOG0 + k * SPACING, ROS2.serialize_cdr(msg, POINT_STAMPED).tobytes()))
    return out


def write_rosbags(
    path: Path, messages, storage: str, version: int = 9, compression: str | None = None
) -> Path:
    writer = Writer(path, version=version, storage_plugin=StoragePlugin[storage.upper()])
    if compression:
        writer.set_compression(CompressionMode[compression.upper()], CompressionFormat.ZSTD)
    with writer:
        conn = writer.add_connection(topics.IK_REQUEST.resolved(), POINT_STAMPED, typestore=ROS2)
        for log_ns, data in messages:
            writer.write(conn, log_ns, data)
    return path


def write_split(path: Path, messages, storage: str) -> Path:
    """A bag split in two files as rosbag2 splits (<name>_0, <name>_1), each written by rosbags."""
    half = len(messages) // 2
    parts = [
        write_rosbags(path.parent / f'{path.name}-part{i}', chunk, storage)
        for i, chunk in enumerate([messages[:half], messages[half:]])
    ]
    path.mkdir()
    infos, names = [], []
    for i, part in enumerate(parts):
        info = yaml.safe_load((part / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        (src,) = info['relative_file_paths']
        name = f'{path.name}_{i}{Path(src).suffix}'
        shutil.move(part / src, path / name)
        shutil.rmtree(part)
        infos.append(info)
        names.append(name)
    merged = infos[0]
    start = infos[0]['starting_time']['nanoseconds_since_epoch']
    end = (
        infos[1]['starting_time']['nanoseconds_since_epoch'] + infos[1]['duration']['nanoseconds']
    )
    merged['relative_file_paths'] = names
    merged['files'] = [{**info['files'][0], 'path': name} for info, name in zip(infos, names)]
    merged['message_count'] = len(messages)
    merged['duration'] = {'nanoseconds': end - start}
    merged['topics_with_message_count'][0]['message_count'] = len(messages)
    (path / 'metadata.yaml').write_text(yaml.safe_dump({'rosbag2_bagfile_information': merged}))
    return path


def downgrade(path: Path, version: int) -> Path:
    """Rewrite a version-8 bag's metadata as rosbag2 version 4-7 wrote it (keys each version
    added removed: 8 ros_distro, 7 type_description_hash, 6 custom_data, 5 files)."""
    doc = yaml.safe_load((path / 'metadata.yaml').read_text())
    info = doc['rosbag2_bagfile_information']
    assert info['version'] == 8
    info['version'] = version
    removed = {8: ['ros_distro'], 7: ['type_description_hash'], 6: ['custom_data'], 5: ['files']}
    for v in range(version + 1, 9):
        for key in removed[v]:
            info.pop(key, None)
            for t in info['topics_with_message_count']:
                t['topic_metadata'].pop(key, None)
    (path / 'metadata.yaml').write_text(yaml.safe_dump(doc))
    if version <= 5 and info['storage_identifier'] == 'sqlite3':
        # a Foxy/Galactic .db3 (sqlite3 schema 2): no schema table, no definitions, no type hashes
        (db3,) = path.glob('*.db3')
        db = sqlite3.connect(db3)
        db.execute('DROP TABLE schema')
        db.execute('DROP TABLE message_definitions')
        db.execute('ALTER TABLE topics DROP COLUMN type_description_hash')
        db.commit()
        db.close()
    return path


def write_ros1(path: Path) -> Path:
    """The same requests as a ROS 1 bag (Noetic types: Header with seq), by rosbags' writer."""
    T = ROS1.types
    with Writer1(path) as writer:
        conn = writer.add_connection(topics.IK_REQUEST.resolved(), POINT_STAMPED, typestore=ROS1)
        for k, (x, y, z, frame) in enumerate(ik_points()):
            stamp = STAMP0 + k
            msg = T[POINT_STAMPED](
                T['std_msgs/msg/Header'](
                    k, T['builtin_interfaces/msg/Time'](*divmod(stamp, 10**9)), frame
                ),
                T['geometry_msgs/msg/Point'](x, y, z),
            )
            writer.write(conn, LOG0 + k * SPACING, ROS1.serialize_ros1(msg, POINT_STAMPED))
    return path


def write_ours(path: Path, messages) -> Path:
    writer = RecordingWriter(path)
    writer.add_topic(topics.IK_REQUEST.resolved(), POINT_STAMPED, RELIABLE)
    for log_ns, data in messages:
        writer.write(topics.IK_REQUEST.resolved(), data, log_ns)
    writer.finish()
    return path


def replay_into_ik_node(start_node, bag: Path) -> dict:
    """Replay `bag` with the replayer executable into a fresh ik_node; answers by stamp."""
    with Probe('replay_bag_probe') as probe:
        node = IkNode(context=probe.context)
        probe.add_node(node)
        solutions, statuses = probe.subscribe(topics.IK_SOLUTION), probe.subscribe(
            topics.IK_STATUS
        )
        proc = start_node(
            'snake_msgs_bridge', 'replayer', extra_args=[str(bag), '--wait-for-subscribers', '20']
        )
        try:
            assert probe.spin_until(lambda: len(statuses) >= N and not proc.alive(), 60.0), (
                len(statuses),
                proc.output(),
            )
            probe.spin_for(0.2)  # nothing more may come
        finally:
            node.destroy_node()
    assert proc.stop() == 0, proc.output()
    answers = {}
    for msg in solutions + statuses:
        answers.setdefault(time_to_ns(msg.header.stamp), []).append(msg)
    return answers


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """Every bag of the same 50 requests, by name; 'ours' is our recorder's writer."""
    root = tmp_path_factory.mktemp('bags')
    messages = ros2_requests()
    out = {
        'ours': write_ours(root / 'ours', messages),
        'sqlite3': write_rosbags(root / 'bag_sqlite3', messages, 'sqlite3'),
        'mcap': write_rosbags(root / 'bag_mcap', messages, 'mcap'),
        'split_mcap': write_split(root / 'split_mcap', messages, 'mcap'),
        'split_sqlite3': write_split(root / 'split_sqlite3', messages, 'sqlite3'),
        'zstd_file_sqlite3': write_rosbags(
            root / 'zstd_file', messages, 'sqlite3', compression='file'
        ),
        'zstd_message_mcap': write_rosbags(
            root / 'zstd_message', messages, 'mcap', compression='message'
        ),
        'ros1': write_ros1(root / 'requests.bag'),
    }
    out['mcap_file'] = out['mcap'] / 'bag_mcap.mcap'
    out['db3_file'] = out['sqlite3'] / 'bag_sqlite3.db3'
    for version in (4, 5, 6, 7, 8):
        for storage in ('sqlite3', 'mcap'):
            bag = write_rosbags(root / f'v{version}_{storage}', messages, storage, version=8)
            out[f'v{version}_{storage}'] = downgrade(bag, version) if version < 8 else bag
    return out


def test_every_format_reads_the_recorded_bytes(bags):
    """read_bag gives the exact recorded CDR bytes and log times of every variant (and ROS 1
    converted to the bytes Jazzy serialises for the same message)."""
    want = ros2_requests()
    for name, path in bags.items():
        bag = read_bag(path)
        assert [(m.log_time_ns, m.data) for m in bag.messages] == want, name
        assert set(bag.topics) == {topics.IK_REQUEST.resolved()}, name
        assert bag.topics[topics.IK_REQUEST.resolved()].type_name == POINT_STAMPED, name
    assert read_bag(bags['v4_sqlite3']).version == 4
    assert read_bag(bags['split_mcap']).describe() == 'rosbag2/mcap, metadata version 9, 2 files'
    assert 'zstd/file' in read_bag(bags['zstd_file_sqlite3']).describe()
    assert read_bag(bags['ros1']).format == 'rosbag1'


_REFERENCE = {}  # the answers to our own recording, replayed first (module scope)


@pytest.mark.parametrize(
    'name',
    [
        'ours',
        'sqlite3',
        'mcap',
        'split_mcap',
        'zstd_file_sqlite3',
        'zstd_message_mcap',
        'ros1',
        'v4_sqlite3',
    ],
)
def test_bag_replayed_into_a_fresh_ik_node_answers_as_our_recording(bags, start_node, name):
    if 'ours' not in _REFERENCE:
        _REFERENCE['ours'] = replay_into_ik_node(start_node, bags['ours'])
    expected = _REFERENCE['ours']
    assert sorted(expected) == [STAMP0 + k for k in range(N)]  # every request answered
    reasons = [
        status_values(m)['reason']
        for v in expected.values()
        for m in v
        if type(m) is topics.IK_STATUS.msg_class
    ]
    assert (
        len(reasons) == N and reasons.count('ok') == N - 4
    ), reasons  # the circle solved, bad input not
    got = expected if name == 'ours' else replay_into_ik_node(start_node, bags[name])
    assert sorted(got) == sorted(expected)
    problems = []
    for stamp, answers in expected.items():
        if len(got[stamp]) != len(answers):
            problems.append(f'{stamp}: {len(got[stamp])} answers, ours {len(answers)}')
            continue
        for a, b in zip(answers, got[stamp]):
            problems += [f'{stamp}{d}' for d in diff_messages(a, b, ignore_keys=['solve_time_us'])]
    assert not problems, '\n'.join(problems[:20])


def bad_bags(root: Path) -> dict:
    """name -> (bag path, reason, words the error must contain)."""
    messages = ros2_requests()
    out = {}
    bag = write_split(root / 'missing', messages, 'mcap')
    (bag / 'missing_1.mcap').unlink()
    out['missing_file'] = (bag, 'missing_file', ['missing_1.mcap', 'relative_file_paths'])
    bag = write_rosbags(root / 'storage', messages, 'sqlite3')
    meta = bag / 'metadata.yaml'
    meta.write_text(
        meta.read_text().replace('storage_identifier: sqlite3', 'storage_identifier: hdf5')
    )
    out['unknown_storage'] = (bag, 'unknown_storage', ["'hdf5'"])
    for storage in ('mcap', 'sqlite3'):
        bag = write_rosbags(root / f'truncated_{storage}', messages, storage)
        (file,) = [f for f in bag.iterdir() if f.name != 'metadata.yaml']
        file.write_bytes(file.read_bytes()[: file.stat().st_size * 2 // 3])
        out[f'truncated_{storage}'] = (bag, 'unreadable', ['truncated', file.name])
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg('float64 size\nstring colour\n', 'acme_msgs/msg/Widget'))
    bag = root / 'unknown_type'
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection('/acme/widget', 'acme_msgs/msg/Widget', typestore=store)
        msg = store.types['acme_msgs/msg/Widget'](1.0, 'red')
        writer.write(conn, LOG0, store.serialize_cdr(msg, 'acme_msgs/msg/Widget'))
    out['unknown_type'] = (bag, 'unknown_type', ['acme_msgs/msg/Widget', '/acme/widget'])
    meta = write_rosbags(root / 'other_definition', messages, 'sqlite3') / 'metadata.yaml'
    info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
    recorded_hash = info['topics_with_message_count'][0]['topic_metadata']['type_description_hash']
    meta.write_text(meta.read_text().replace(recorded_hash, 'RIHS01_' + '0' * 64))
    out['type_mismatch'] = (meta.parent, 'type_mismatch', [POINT_STAMPED, 'RIHS01_' + '0' * 64])
    meta = write_rosbags(root / 'future', messages, 'mcap') / 'metadata.yaml'
    meta.write_text(meta.read_text().replace('version: 9', 'version: 10'))
    out['unsupported_version'] = (meta.parent, 'unsupported_version', ['version 10'])
    out['no_metadata'] = (root / 'future', 'no_metadata', ['metadata.yaml'])  # after unlink below
    (root / 'notes.txt').write_text('not a bag')
    out['unknown_format'] = (root / 'notes.txt', 'unknown_format', ['notes.txt'])
    out['not_found'] = (root / 'nothing.mcap', 'not_found', ['nothing.mcap'])
    return out


@pytest.mark.partial_recordings       # truncated .mcap files on purpose
def test_bad_bags_get_their_reason(tmp_path):
    cases = bad_bags(tmp_path)
    for name, (path, reason, words) in cases.items():
        if name == 'no_metadata':
            (path / 'metadata.yaml').unlink()
        with pytest.raises(BagError) as caught:
            read_bag(path)
        assert caught.value.reason == reason, (name, caught.value)
        assert all(w in str(caught.value) for w in words), (name, str(caught.value))


@pytest.mark.partial_recordings       # truncated .mcap files on purpose
def test_replayer_exits_2_naming_what_is_wrong_with_a_bag(start_node, tmp_path):
    cases = {
        k: v
        for k, v in bad_bags(tmp_path).items()
        if k
        in (
            'missing_file',
            'unknown_storage',
            'truncated_mcap',
            'truncated_sqlite3',
            'unknown_type',
            'type_mismatch',
        )
    }
    procs = {
        name: start_node('snake_msgs_bridge', 'replayer', extra_args=[str(path)])
        for name, (path, _, _) in cases.items()
    }
    for name, proc in procs.items():
        assert proc.proc.wait(60) == 2, (name, proc.output())
        log = proc.output()
        assert f'cannot replay ({cases[name][1]})' in log and all(
            w in log for w in cases[name][2]
        ), (name, log)
        assert 'Traceback' not in log, (name, log)


def write_old_planner_bag(path: Path, hours_old: float = 5.0) -> tuple[Path, int, int]:
    """/joint_states at 50 Hz (q = 0) for 3 s and one plan request at 1 s, recorded (and
    stamped) `hours_old` hours ago, by rosbags' writer. Returns (bag, first, last log time)."""
    from snake_description import default_model
    import time

    T = ROS2.types
    start = time.time_ns() - int(hours_old * 3600e9)
    names = list(default_model().joint_names)

    def header(ns, frame=''):
        return T['std_msgs/msg/Header'](
            T['builtin_interfaces/msg/Time'](*divmod(ns, 10**9)), frame
        )

    with Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        states = writer.add_connection(
            topics.JOINT_STATES.resolved(), 'sensor_msgs/msg/JointState', typestore=ROS2
        )
        plans = writer.add_connection(
            topics.PLAN_REQUEST.resolved(), 'geometry_msgs/msg/PoseArray', typestore=ROS2
        )
        stamps = [start + k * 20_000_000 for k in range(150)]
        for ns in stamps:
            msg = T['sensor_msgs/msg/JointState'](
                header(ns), names, np.zeros(6), np.zeros(6), np.zeros(0)
            )
            writer.write(states, ns, ROS2.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))
            if ns == stamps[50]:
                poses = [
                    T['geometry_msgs/msg/Pose'](
                        T['geometry_msgs/msg/Point'](*map(float, p)),
                        T['geometry_msgs/msg/Quaternion'](0.0, 0.0, 0.0, 1.0),
                    )
                    for p in paper_circle(10)[:3]
                ]
                request = T['geometry_msgs/msg/PoseArray'](
                    header(ns + 1, topics.BASE_FRAME), poses
                )
                writer.write(
                    plans, ns + 1, ROS2.serialize_cdr(request, 'geometry_msgs/msg/PoseArray')
                )
    return path, stamps[0], stamps[-1]


def replay_into_planner(start_node, bag: Path, sim_time: bool) -> dict:
    params = [Parameter('use_sim_time', value=sim_time)]
    with Probe('replay_planner_probe') as probe:
        nodes = [
            ObstacleNode(
                context=probe.context,
                parameter_overrides=params + [Parameter('scene', value='default')],
            ),
            PlannerNode(context=probe.context, parameter_overrides=params),
        ]
        for node in nodes:
            probe.add_node(node)
        got = {
            t.resolved(): probe.subscribe(t)
            for t in (topics.PLAN_STATUS, topics.PLAN_TRAJECTORY, topics.JOINT_COMMAND)
        }
        args = [str(bag), '--wait-for-subscribers', '20'] + (
            ['--clock', '100'] if sim_time else []
        )
        proc = start_node('snake_msgs_bridge', 'replayer', extra_args=args)
        try:
            assert probe.spin_until(lambda: not proc.alive(), 60.0), proc.output()
            probe.spin_for(0.5)
        finally:
            for node in nodes:
                node.destroy_node()
    assert proc.stop() == 0, proc.output()
    return got


def test_old_bag_into_a_sim_time_planner_plans_as_live(start_node, tmp_path):
    """Hours-old /joint_states and a plan request, replayed with --clock into planner_node
    (and obstacle_node) started with use_sim_time: the plan is answered OK (no
    stale_joint_states) with the same trajectory as a wall-clock planner fed the same bag,
    and the planner's commands carry the recorded time, not today's."""
    bag, first, last = write_old_planner_bag(tmp_path / 'old_bag')
    sim = replay_into_planner(start_node, bag, sim_time=True)
    wall = replay_into_planner(start_node, bag, sim_time=False)
    for got in (sim, wall):
        (status,) = got[topics.PLAN_STATUS.resolved()]
        assert status_values(status)['reason'] == 'ok', status_values(status)
        assert time_to_ns(status.header.stamp) == first + 50 * 20_000_000 + 1
    (a,), (b,) = wall[topics.PLAN_TRAJECTORY.resolved()], sim[topics.PLAN_TRAJECTORY.resolved()]
    assert not diff_messages(a, b)
    assert not diff_messages(
        wall[topics.PLAN_STATUS.resolved()][0],
        sim[topics.PLAN_STATUS.resolved()][0],
        ignore_fields=['message'],
        ignore_keys=['planning_time_s'],
    )
    commands = [time_to_ns(m.header.stamp) for m in sim[topics.JOINT_COMMAND.resolved()]]
    assert len(commands) >= 50  # streamed for the rest of the bag
    assert all(first <= t <= last for t in commands), (first, last, commands[:3])
    wall_commands = [time_to_ns(m.header.stamp) for m in wall[topics.JOINT_COMMAND.resolved()]]
    assert wall_commands and min(wall_commands) > last + 3600e9  # the control: today's clock


def test_ros1_type_with_another_layout_is_migrated_by_rosbags_and_said_so(tmp_path):
    """visualization_msgs/Marker gained fields in ROS 2: rosbags' converter migrates it
    field by field (the new fields take defaults) and the bag's notes say so."""
    from rclpy.serialization import deserialize_message
    from rosbags.convert.converter import default_message
    from visualization_msgs.msg import Marker
    marker = default_message(ROS1, 'visualization_msgs/msg/Marker')
    marker.ns, marker.id, marker.text = 'obstacles', 7, 'sphere'
    marker.scale.x = 0.012
    path = tmp_path / 'markers.bag'
    with Writer1(path) as writer:
        conn = writer.add_connection('/markers', 'visualization_msgs/msg/Marker', typestore=ROS1)
        writer.write(conn, LOG0, ROS1.serialize_ros1(marker, 'visualization_msgs/msg/Marker'))
    bag = read_bag(path)
    assert any(n.startswith('visualization_msgs/msg/Marker: ROS 1 and ROS 2 layouts differ')
               for n in bag.notes), bag.notes
    (m,) = bag.messages
    got = deserialize_message(m.data, Marker)
    assert (got.ns, got.id, got.text, got.scale.x) == ('obstacles', 7, 'sphere', 0.012)
    assert got.texture_resource == '' and got.mesh_file.filename == ''
