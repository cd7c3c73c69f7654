"""
cdr_trajectory against readers and writers it shares nothing with.

Rclpy's own serialization and rosbags' CDR (both endians), over point layouts that change the
alignment (counts 0-7, some fields empty, uneven counts), and broken bytes.
"""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import get_typestore, Stores
from snake_msgs_bridge.cdr_trajectory import (decode_joint_trajectory, encode_joint_trajectory,
                                              view_of_arrays)
from snake_msgs_bridge.errors import MessageError
from snake_msgs_bridge.trajectory import arrays_to_joint_trajectory, joint_trajectory_to_arrays
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

STORE = get_typestore(Stores.ROS2_JAZZY)
TYPE = 'trajectory_msgs/msg/JointTrajectory'
FIELDS = ('positions', 'velocities', 'accelerations', 'effort')


def rosbags_message(rng, n_points, counts, names, frame='base_link'):
    T = STORE.types
    points = []
    for k in range(n_points):
        c = counts(k)
        points.append(T['trajectory_msgs/msg/JointTrajectoryPoint'](
            *(rng.normal(size=c[i]) for i in range(4)),
            T['builtin_interfaces/msg/Duration'](sec=k // 3,
                                                 nanosec=int(rng.integers(0, 10 ** 9)))))
    stamp = T['builtin_interfaces/msg/Time']
    sec = -3 if frame == '' else 17
    header = T['std_msgs/msg/Header'](stamp=stamp(sec=sec, nanosec=999_999_999),
                                      frame_id=frame)
    return T[TYPE](header=header, joint_names=names, points=points)


def same(view, msg):
    assert (
        view.header.stamp.sec,
        view.header.stamp.nanosec) == (
        msg.header.stamp.sec,
        msg.header.stamp.nanosec)
    assert view.header.frame_id == msg.header.frame_id and list(
        view.joint_names) == list(msg.joint_names)
    assert view.n_points == len(msg.points)
    for got, want in zip(view.points, msg.points):
        for f in FIELDS:
            assert np.array_equal(getattr(got, f), np.asarray(getattr(want, f), dtype=float)), f
        got_t, want_t = got.time_from_start, want.time_from_start
        assert (got_t.sec, got_t.nanosec) == (want_t.sec, want_t.nanosec)


LAYOUTS = {
    'six_each': lambda k: (6, 6, 6, 0),
    'all_fields': lambda k: (6, 6, 6, 6),
    'odd_counts': lambda k: (3, 0, 5, 1),
    'positions_only': lambda k: (7, 0, 0, 0),
    'uneven': lambda k: (6, k % 3, 6, (k * 5) % 4),
    'empty_points': lambda k: (0, 0, 0, 0),
}


@pytest.mark.parametrize('layout', sorted(LAYOUTS))
@pytest.mark.parametrize('n_points', [0, 1, 2, 3, 100])
@pytest.mark.parametrize('little', [True, False])
def test_decode_reads_what_rosbags_writes(layout, n_points, little):
    rng = np.random.default_rng(n_points)
    names = [
        'insertion',
        'plane',
        'bend_1'] if layout == 'odd_counts' else [
        'a',
        'bb',
        'ccc',
        'dddd',
        'e',
        'f']
    msg = rosbags_message(
        rng,
        n_points,
        LAYOUTS[layout],
        names,
        frame='' if n_points == 3 else 'base_link')
    raw = bytes(STORE.serialize_cdr(msg, TYPE, little_endian=little))
    same(decode_joint_trajectory(raw), msg)


@pytest.mark.parametrize('layout', sorted(LAYOUTS))
def test_encode_is_read_back_by_rosbags_and_rclpy(layout):
    rng = np.random.default_rng(3)
    names = ['a', 'bb', 'ccc', 'dddd', 'e', 'f']
    msg = rosbags_message(rng, 40, LAYOUTS[layout], names)
    view = decode_joint_trajectory(bytes(STORE.serialize_cdr(msg, TYPE)))
    effort = rng.normal(size=(40, 6))
    out = encode_joint_trajectory(view, effort)
    for f, back in (('rosbags', STORE.deserialize_cdr(out, TYPE)),
                    ('rclpy', deserialize_message(out, JointTrajectory))):
        assert list(back.joint_names) == names and back.header.frame_id == 'base_link', f
        for k, (got, want) in enumerate(zip(back.points, msg.points)):
            for field in FIELDS[:3]:
                assert np.array_equal(
                    np.asarray(
                        getattr(
                            got, field)), getattr(
                        want, field)), (f, k, field)
            assert np.array_equal(np.asarray(got.effort), effort[k]), (f, k)
            assert got.time_from_start.nanosec == want.time_from_start.nanosec
    assert out == bytes(
        STORE.serialize_cdr(
            STORE.deserialize_cdr(
                out, TYPE), TYPE)), 'padding is not zero'


def test_a_message_rclpy_serialized_reads_as_the_message_does():
    msg = JointTrajectory(joint_names=['insertion', 'plane'])
    msg.header.frame_id = 'base_link'
    msg.header.stamp.sec = 5
    for k in range(30):
        msg.points.append(JointTrajectoryPoint(
            positions=[0.01 * k, -0.02 * k], velocities=[1.0, float(k)]))
        msg.points[-1].time_from_start.nanosec = 1000 * k
    view = decode_joint_trajectory(serialize_message(msg))
    a, b = (joint_trajectory_to_arrays(m, ['plane', 'insertion'], require=('positions',
                                                                           'velocities'))
            for m in (view, msg))
    for x, y in zip(a, b):
        assert (x is None and y is None) or np.array_equal(x, y)


def trajectory(nan=False, short_velocity=False, times=(0, 1, 2, 3)):
    msg = JointTrajectory(joint_names=['insertion', 'plane'])
    for k, t in enumerate(times):
        msg.points.append(JointTrajectoryPoint(positions=[0.0,
                                                          float('nan') if nan and k == 2 else 0.0],
                                               velocities=[0.0] * (1 if short_velocity and k == 1
                                                                   else 2)))
        msg.points[-1].time_from_start.sec = t
    return msg


@pytest.mark.parametrize('msg, require, reason', [
    (trajectory(nan=True), ('positions',), 'non_finite'),
    (trajectory(short_velocity=True), ('positions',), 'length_mismatch'),
    (trajectory(), ('effort',), 'missing_field'),
    (trajectory(times=(0, 2, 1, 3)), ('positions',), 'non_increasing_time'),
    (trajectory(times=()), ('positions',), 'empty_trajectory'),
])
def test_the_same_errors_for_the_view_as_for_the_message(msg, require, reason):
    reasons = []
    for m in (msg, decode_joint_trajectory(serialize_message(msg))):
        with pytest.raises(MessageError) as e:
            joint_trajectory_to_arrays(m, ['insertion', 'plane'], require=require)
        reasons.append((e.value.reason, str(e.value)))
    assert reasons[0] == reasons[1] and reasons[0][0] == reason


@pytest.mark.parametrize('cut', [1, 5, 40, 300])
def test_truncated_or_foreign_bytes_are_a_bad_cdr_error(cut):
    rng = np.random.default_rng(1)
    raw = bytes(
        STORE.serialize_cdr(
            rosbags_message(
                rng, 10, LAYOUTS['six_each'], [
                    'a', 'b']), TYPE))
    with pytest.raises(MessageError) as e:
        decode_joint_trajectory(raw[:-cut])
    assert e.value.reason == 'bad_cdr'
    with pytest.raises(MessageError):
        decode_joint_trajectory(b'\x07\x00' + raw[2:])


@pytest.mark.parametrize('fields', [('positions', 'velocities', 'accelerations'), ('positions',),
                                    ('effort', 'positions'), ()])
@pytest.mark.parametrize('n_points', [0, 1, 7, 500])
def test_arrays_encode_to_the_bytes_rclpy_serializes_for_the_same_message(fields, n_points):
    rng = np.random.default_rng(n_points)
    names = ['insertion', 'roll', 'bend_1', 'bend_2', 'bend_3', 'bend_4']
    # times off the nanosecond grid, halves included (rounding), and past a second
    times = np.sort(rng.uniform(0.0, 7.0, n_points))
    times[::3] = np.round(times[::3] * 2e9) / 2e9
    columns = {f: rng.normal(size=(n_points, 6)) for f in fields}
    stamp = 1_798_208_080_281_554_381
    msg = arrays_to_joint_trajectory(names, times, **columns, stamp_ns=stamp, frame_id='base_link')
    ours = encode_joint_trajectory(view_of_arrays(names, times, columns, stamp, 'base_link'))
    theirs = serialize_message(msg)
    # rclpy's bytes: its padding is not zeroed and bytes of its buffer follow the message
    # (52 after 1344 here), so they are compared as rosbags writes them again (zero padding);
    # rosbags refuses a length that is not the message's
    canonical = bytes(STORE.serialize_cdr(STORE.deserialize_cdr(theirs[:len(ours)], TYPE), TYPE))
    assert ours == canonical
    back = deserialize_message(ours, JointTrajectory)
    assert back == msg


def test_arrays_that_make_no_message_are_refused_alike():
    names = ['a', 'b']
    for times, columns, stamp in (([0.0, np.nan], {}, 0),
                                  ([0.0], {'positions': np.zeros((1, 3))}, 0),
                                  ([0.0], {}, -1)):
        with pytest.raises(ValueError):
            arrays_to_joint_trajectory(names, times, **columns, stamp_ns=stamp)
        with pytest.raises(ValueError):
            view_of_arrays(names, times, columns, stamp)
    with pytest.raises(ValueError):
        view_of_arrays(names, [0.0], {'torques': np.zeros((1, 2))})
