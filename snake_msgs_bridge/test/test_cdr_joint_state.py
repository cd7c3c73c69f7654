"""
cdr_joint_state and cdr_geometry against readers and writers they share nothing with.

rosbags' CDR (its serializer writes zero padding: byte for byte; its deserializer, both
endians), rclpy's serialize_message / deserialize_message (rclpy leaves padding bytes and a
tail uninitialised, so its bytes are compared outside our padding only) and a real
subscription's raw bytes; layouts that change the alignment (0-7 joints, names of every
length mod 4, fields empty or not); broken bytes.
"""

from geometry_msgs.msg import PointStamped, PoseArray
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import get_typestore, Stores
from sensor_msgs.msg import JointState
from snake_msgs_bridge import topics
from snake_msgs_bridge.cdr_geometry import (PointStampedEncoder, PoseArrayEncoder, quaternions,
                                            restamp)
from snake_msgs_bridge.cdr_joint_state import (decode_joint_state, encode_joint_state,
                                               JointStateEncoder, JointStateReader)
from snake_msgs_bridge.errors import MessageError
from snake_msgs_bridge.geometry import (array_to_point_stamped, matrices_to_pose_array,
                                        matrix_to_quaternion,
                                        pose_to_matrix)
from snake_msgs_bridge.joint_state import arrays_to_joint_state
from snake_msgs_bridge.node_inputs import positions_or_log
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.testing.probe import Probe

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
JS = 'sensor_msgs/msg/JointState'
NAMES = ['insertion', 'plane', 'bend_1', 'bend_2', 'bend_3', 'bend_4', 'x']
FILLS = [(True, True, True), (True, False, False), (True, True, False), (False, False, True),
         (False, False, False)]


def rosbags_joint_state(names, values, sec, nanosec, frame=''):
    header = T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](
        sec=sec, nanosec=nanosec), frame_id=frame)
    return T[JS](header=header, name=list(names),
                 **{f: (np.zeros(0) if v is None else np.asarray(v, float))
                    for f, v in zip(('position', 'velocity', 'effort'), values)})


def case(n, fill, seed):
    rng = np.random.default_rng(seed)
    names = [NAMES[k][:1 + (k + seed) % 9] + str(k) for k in range(n)]
    values = [rng.normal(size=n) if f else None for f in fill]
    return names, values


def padding_mask(ours: bytes, names, frame: str) -> np.ndarray:
    """Return True where `ours` holds data (not padding), by walking the layout again."""
    mask = np.zeros(len(ours), bool)
    mask[:4] = True
    pos = 4

    def take(k):
        nonlocal pos
        mask[pos:pos + k] = True
        pos += k

    def align(k):
        nonlocal pos
        pos += -(pos - 4) % k
    take(8)
    for text in [frame]:
        align(4)
        take(4 + len(text) + 1)
    align(4)
    take(4)
    for text in names:
        align(4)
        take(4 + len(text.encode()) + 1)
    for field in range(3):
        align(4)
        n = int.from_bytes(ours[pos:pos + 4], 'little')
        take(4)
        if n:
            align(8)
            take(8 * n)
    assert pos == len(ours)
    return mask


@pytest.mark.parametrize('n', range(8))
@pytest.mark.parametrize('fill', FILLS)
def test_encode_is_what_rosbags_writes_and_rclpy_reads(n, fill):
    names, values = case(n, fill, n)
    stamp = 1_765_000_000_123_456_789 + n
    ours = encode_joint_state(names, *values, stamp_ns=stamp)
    want = rosbags_joint_state(names, values, stamp // 10**9, stamp % 10**9)
    assert ours == bytes(STORE.serialize_cdr(want, JS))
    back = deserialize_message(ours, JointState)
    assert list(back.name) == names and time_to_ns(back.header.stamp) == stamp
    for f, v in zip(('position', 'velocity', 'effort'), values):
        assert np.array_equal(getattr(back, f), [] if v is None else v)
    # rclpy's own bytes for the message the nodes built before: equal outside our padding
    theirs = serialize_message(arrays_to_joint_state(names, *values, stamp_ns=stamp))
    assert len(theirs) >= len(ours)
    mask = padding_mask(ours, names, '')
    a, b = np.frombuffer(ours, np.uint8), np.frombuffer(theirs[:len(ours)], np.uint8)
    assert np.array_equal(a[mask], b[mask]) and not np.any(a[~mask])


@pytest.mark.parametrize('n', range(8))
@pytest.mark.parametrize('fill', FILLS)
@pytest.mark.parametrize('little', [True, False])
def test_decode_reads_what_rosbags_writes(n, fill, little):
    names, values = case(n, fill, n + 11)
    frame = 'frame_' + 'x' * n
    msg = rosbags_joint_state(names, values, -3 if n == 2 else 17, 999_999_999, frame)
    raw = bytes(STORE.serialize_cdr(msg, JS, little_endian=little))
    view = decode_joint_state(raw)
    assert (view.header.stamp.sec, view.header.stamp.nanosec) == (msg.header.stamp.sec,
                                                                  999_999_999)
    assert view.header.frame_id == frame and view.name == names
    for f, v in zip(('position', 'velocity', 'effort'), values):
        got = getattr(view, f)
        assert got.dtype == np.float64 and np.array_equal(got, np.zeros(0) if v is None else v)
    if little:
        assert decode_joint_state(serialize_message(deserialize_message(raw, JointState))
                                  ).name == names


def test_nan_and_inf_survive_both_ways():
    q = [float('nan'), float('inf'), -float('inf'), 0.0, -0.0, 1e-310]
    raw = encode_joint_state(NAMES[:6], q, stamp_ns=0)
    got = decode_joint_state(raw).position
    assert np.array_equal(got, q, equal_nan=True) and np.signbit(got[4])
    back = STORE.deserialize_cdr(raw, JS)
    assert np.array_equal(back.position, q, equal_nan=True)


def test_encoder_refuses_what_it_cannot_write():
    enc = JointStateEncoder(NAMES[:3], ('position',))
    with pytest.raises(ValueError):
        enc.encode(0, [1.0, 2.0])
    with pytest.raises(ValueError):
        enc.encode(0, [1.0, 2.0, 3.0], velocity=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        enc.encode(0)
    with pytest.raises(ValueError):
        enc.encode(-1, [1.0, 2.0, 3.0])
    with pytest.raises(ValueError):
        JointStateEncoder(NAMES[:3], ('positions',))


@pytest.mark.parametrize('cut', [0, 3, 4, 11, 15, 20, 40, 120, -1])
def test_truncated_or_foreign_bytes_are_bad_cdr(cut):
    raw = encode_joint_state(NAMES[:6], np.arange(6.0), np.arange(6.0), stamp_ns=5)
    with pytest.raises(MessageError) as e:
        decode_joint_state(raw[:cut] if cut >= 0 else raw[:-8])
    assert e.value.reason == 'bad_cdr'
    bogus = bytearray(raw)
    bogus[20:24] = (10 ** 6).to_bytes(4, 'little')   # the name count runs past the end
    with pytest.raises(MessageError):
        decode_joint_state(bytes(bogus))
    with pytest.raises(MessageError):
        decode_joint_state(b'\x07\x01\x00\x00' + raw[4:])


def transforms(seed, n=6):
    rng = np.random.default_rng(seed)
    out = np.tile(np.eye(4), (n, 1, 1))
    for k in range(n):
        a = rng.normal(size=4)
        a /= np.linalg.norm(a)
        x, y, z, w = a
        out[k, :3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                          [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                          [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
        out[k, :3, 3] = rng.normal(size=3)
    out[0, :3, :3] = np.diag([1.0, -1.0, -1.0])   # trace -1: Shepperd's other branch
    return out


@pytest.mark.parametrize('frame', ['base_link', '', 'abc', 'abcd'])
def test_geometry_encoders_write_what_rosbags_writes_and_rclpy_reads(frame):
    Ts = transforms(len(frame))
    stamp = 1_765_000_000_000_000_001
    tip = PointStampedEncoder(frame).encode(stamp, Ts[-1, :3, 3])
    want = array_to_point_stamped(Ts[-1, :3, 3], stamp, frame)
    back = deserialize_message(tip, PointStamped)
    assert back == want
    assert STORE.deserialize_cdr(tip, 'geometry_msgs/msg/PointStamped').point.x == want.point.x
    assert tip == bytes(STORE.serialize_cdr(STORE.deserialize_cdr(
        serialize_message(want), 'geometry_msgs/msg/PointStamped'),
        'geometry_msgs/msg/PointStamped'))
    for n in (0, 1, 6):
        poses = PoseArrayEncoder(frame, n).encode(stamp, Ts[:n])
        want = matrices_to_pose_array(Ts[:n], stamp, frame)
        back = deserialize_message(poses, PoseArray)
        assert back.header == want.header and len(back.poses) == n
        for got, w, T in zip(back.poses, want.poses, Ts):
            assert got.position == w.position
            o, p = got.orientation, w.orientation   # vectorised Shepperd, same branches
            np.testing.assert_allclose([o.x, o.y, o.z, o.w], [p.x, p.y, p.z, p.w], atol=1e-15)
            np.testing.assert_allclose(pose_to_matrix(got), T, atol=1e-12)
        theirs = STORE.deserialize_cdr(poses, 'geometry_msgs/msg/PoseArray')
        assert bytes(STORE.serialize_cdr(theirs, 'geometry_msgs/msg/PoseArray')) == poses
        assert len(theirs.poses) == n and theirs.header.frame_id == frame


@pytest.mark.parametrize('frame', ['base_link', '', 'abc'])
@pytest.mark.parametrize('new', [0, 1, 999_999_999, 1_765_000_000_123_456_789, 2**31 * 10**9 - 1])
def test_restamp_is_encoding_with_the_new_stamp(frame, new):
    Ts = transforms(len(frame))
    old = 1_765_000_000_000_000_001
    tip, poses = PointStampedEncoder(frame), PoseArrayEncoder(frame, 6)
    assert restamp(tip.encode(old, Ts[-1, :3, 3]), new) == tip.encode(new, Ts[-1, :3, 3])
    assert restamp(poses.encode(old, Ts[:6]), new) == poses.encode(new, Ts[:6])
    state = encode_joint_state(NAMES, np.full(len(NAMES), 0.3), stamp_ns=old)
    back = deserialize_message(restamp(state, new), JointState)
    assert time_to_ns(back.header.stamp) == new and list(back.position) == [0.3] * len(NAMES)


def test_raw_publish_and_raw_take_over_dds():
    """Bytes we publish reach a message subscriber intact; a message published reads back."""
    probe = Probe('cdr_joint_state_probe')
    try:
        raw_in, msgs_in = [], []
        probe.node.create_subscription(JointState, topics.JOINT_STATES.name, raw_in.append,
                                       topics.JOINT_STATES.qos, raw=True)
        probe.node.create_subscription(JointState, topics.JOINT_STATES.name, msgs_in.append,
                                       topics.JOINT_STATES.qos)
        pub = probe.node.create_publisher(JointState, topics.JOINT_STATES.name,
                                          topics.JOINT_STATES.qos)
        q = np.array([0.01, -0.5, 0.25, 0.125, -1.0, 3.0])
        ours = encode_joint_state(NAMES[:6], q, -q, 2 * q, stamp_ns=42_000_000_007)
        pub.publish(ours)
        pub.publish(arrays_to_joint_state(NAMES[:6], q, stamp_ns=43))
        assert probe.spin_until(lambda: len(raw_in) == 2 and len(msgs_in) == 2, timeout=10.0)
        assert msgs_in[0] == arrays_to_joint_state(NAMES[:6], q, -q, 2 * q,
                                                   stamp_ns=42_000_000_007)
        assert raw_in[0][:len(ours)] == ours
        view = decode_joint_state(raw_in[1])
        assert view.name == NAMES[:6] and np.array_equal(view.position, q)
        assert view.velocity.size == 0 and time_to_ns(view.header.stamp) == 43
    finally:
        probe.close()


def test_vectorised_quaternions_match_the_scalar_shepperd_on_every_branch():
    Rs = transforms(3, n=200)[:, :3, :3]
    Rs[1], Rs[2], Rs[3] = np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0]), np.eye(3)
    got = quaternions(Rs)
    want = np.array([matrix_to_quaternion(R) for R in Rs])
    np.testing.assert_allclose(got, want, atol=1e-15)


class _Quiet:
    """A logger that drops what it is told (the full check's rejections)."""

    def error(self, *args, **kwargs):
        pass

    warning = error


def test_reader_short_way_accepts_only_what_the_full_check_accepts():
    """
    Check the short way against the full check on random states, good and bad.

    Order, unknown, missing, duplicate names, NaN, lengths, stamps, frames, big endian:
    the short way's answer equals the full check's whenever it gives one, and every state
    the full check refuses gets None (so its reason is found).
    """
    rng = np.random.default_rng(5)
    model = NAMES[:6]
    reader = JointStateReader(model)
    shorts = 0
    for k in range(600):
        names = list(model)
        kind = k % 10
        if kind == 1:
            rng.shuffle(names)
        elif kind == 2:
            names[int(rng.integers(6))] = 'elbow'
        elif kind == 3:
            names = names[:5]
        elif kind == 4:
            names[0] = names[1]
        n = len(names)
        values = [rng.normal(size=n), rng.normal(size=n) if k % 3 else None,
                  rng.normal(size=n) if k % 4 else None]
        if kind == 5:
            values[int(rng.integers(3)) if values[1] is not None else 0][0] = np.nan
        if kind == 6:
            values[0] = rng.normal(size=n - 1)
        if kind == 7 and values[2] is not None:
            values[2] = rng.normal(size=n + 1)
        sec, nanosec = (-1, 5) if kind == 8 else (int(rng.integers(0, 2**31)), 999_999_999)
        frame = 'f' * int(rng.integers(0, 9))
        msg = rosbags_joint_state(names, values, sec, nanosec, frame)
        raw = bytes(STORE.serialize_cdr(msg, JS, little_endian=kind != 9))
        for check_stamp in (False, True):
            full = positions_or_log(decode_joint_state(raw), model, _Quiet(),
                                    check_stamp=check_stamp)
            short = reader.positions(raw, check_stamp=check_stamp)
            if kind == 0:
                assert short is not None, k   # the usual state takes the short way
            if full is None:
                assert short is None, (k, kind)
            elif short is not None:
                shorts += 1
                assert short[0] == sec * 10**9 + nanosec
                assert short[1].tobytes() == full.tobytes()
    assert shorts >= 120
