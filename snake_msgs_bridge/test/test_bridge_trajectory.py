"""JointTrajectory conversions without rclpy.init: round trips, reordering by name, errors."""
from builtin_interfaces.msg import Duration
import numpy as np
import pytest
from snake_msgs_bridge.errors import MessageError
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.trajectory import (arrays_to_joint_trajectory, duration_to_s,
                                          joint_trajectory_to_arrays, s_to_duration, set_effort)
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

NAMES = ['a', 'b', 'c']


def _traj(names, rows, times=None, **fields):
    """Return a JointTrajectory built by hand (independent of the code under test)."""
    msg = JointTrajectory(joint_names=list(names))
    times = times if times is not None else [0.1 * (k + 1) for k in range(len(rows))]
    for k, row in enumerate(rows):
        sec = int(times[k])
        p = JointTrajectoryPoint(positions=[float(v) for v in row],
                                 time_from_start=Duration(
                                     sec=sec, nanosec=int(round((times[k] - sec) * 1e9))))
        for f, values in fields.items():
            setattr(p, f, [float(v) for v in values[k]])
        msg.points.append(p)
    return msg


def test_round_trip_keeps_every_field_and_the_stamp():
    rng = np.random.default_rng(3)
    t = np.array([0.0, 0.25, 1.5, 2.000000001])
    q, qd, qdd, tau = (rng.normal(size=(4, 3)) for _ in range(4))
    msg = arrays_to_joint_trajectory(NAMES, t, q, qd, qdd, tau, stamp_ns=5_000_000_003,
                                     frame_id='base_link')
    assert time_to_ns(msg.header.stamp) == 5_000_000_003 and msg.header.frame_id == 'base_link'
    assert msg.points[3].time_from_start.sec == 2 and msg.points[3].time_from_start.nanosec == 1
    out = joint_trajectory_to_arrays(msg, NAMES, require=('positions', 'velocities',
                                                          'accelerations', 'effort'))
    np.testing.assert_allclose(out.times, t, atol=1e-9)
    for got, want in zip(out[1:], (q, qd, qdd, tau)):
        np.testing.assert_array_equal(got, want)


def test_columns_follow_the_callers_names():
    msg = _traj(
        ['c', 'a', 'b'], [[3, 1, 2], [30, 10, 20]], velocities=[[0.3, 0.1, 0.2], [3, 1, 2]])
    out = joint_trajectory_to_arrays(msg, NAMES)
    np.testing.assert_array_equal(out.positions, [[1, 2, 3], [10, 20, 30]])
    np.testing.assert_array_equal(out.velocities, [[0.1, 0.2, 0.3], [1, 2, 3]])
    assert out.accelerations is None and out.effort is None
    np.testing.assert_allclose(out.times, [0.1, 0.2])


def test_fields_left_empty_everywhere_are_none():
    msg = arrays_to_joint_trajectory(NAMES, [0.5], positions=[[1, 2, 3]])
    assert list(msg.points[0].velocities) == [] and list(msg.points[0].effort) == []
    out = joint_trajectory_to_arrays(msg, NAMES)
    assert out.velocities is None and out.accelerations is None and out.effort is None


def test_duration_conversions():
    assert duration_to_s(Duration(sec=3, nanosec=500_000_000)) == 3.5
    d = s_to_duration(1.999999999)
    assert (d.sec, d.nanosec) == (1, 999_999_999)


@pytest.mark.parametrize('msg, require, reason', [
    (_traj(['a', 'b', 'x'], [[1, 2, 3]]), ('positions',), 'unknown_joint'),
    (_traj(['a', 'b'], [[1, 2]]), ('positions',), 'missing_joint'),
    (_traj(['a', 'b', 'b', 'c'], [[1, 2, 2, 3]]), ('positions',), 'duplicate_joint'),
    (JointTrajectory(joint_names=NAMES), ('positions',), 'empty_trajectory'),
    (_traj(NAMES, [[1, 2]]), ('positions',), 'length_mismatch'),
    (_traj(NAMES, [[1, 2, 3], [1, 2, 3]], velocities=[[1, 2, 3], []]), ('positions',),
     'length_mismatch'),
    (_traj(NAMES, [[1, 2, 3]], velocities=[[1, 2, 3, 4]]), ('positions',), 'length_mismatch'),
    (_traj(NAMES, [[1, 2, 3]]), ('positions', 'accelerations'), 'missing_field'),
    (_traj(NAMES, [[]]), ('positions',), 'missing_field'),
    (_traj(NAMES, [[1, float('nan'), 3]]), ('positions',), 'non_finite'),
    (_traj(NAMES, [[1, 2, 3]], effort=[[1, float('-inf'), 3]]), ('positions',), 'non_finite'),
    (
        _traj(NAMES, [[1, 2, 3], [1, 2, 3]], times=[0.5, 0.5]), ('positions',),
        'non_increasing_time'),
    (_traj(NAMES, [[1, 2, 3], [1, 2, 3], [1, 2, 3]], times=[0.1, 0.3, 0.2]), ('positions',),
     'non_increasing_time'),
])
def test_bad_trajectories_raise_with_reason(msg, require, reason):
    with pytest.raises(MessageError) as err:
        joint_trajectory_to_arrays(msg, NAMES, require=require)
    assert err.value.reason == reason
    assert str(err.value)


def test_states_order_accepts_equal_times_and_refuses_only_going_back():
    same = _traj(NAMES, [[1, 2, 3], [4, 5, 6], [7, 8, 9]], times=[0.0, 0.0, 0.0])
    states = joint_trajectory_to_arrays(same, NAMES, time_order='non_decreasing')
    np.testing.assert_array_equal(states.times, [0.0, 0.0, 0.0])
    repeated = _traj(NAMES, [[1, 2, 3], [4, 5, 6], [7, 8, 9]], times=[0.1, 0.1, 0.2])
    joint_trajectory_to_arrays(repeated, NAMES, time_order='non_decreasing')
    with pytest.raises(MessageError) as err:            # a motion still needs increasing times
        joint_trajectory_to_arrays(same, NAMES)
    assert err.value.reason == 'non_increasing_time'
    back = _traj(NAMES, [[1, 2, 3], [4, 5, 6], [7, 8, 9]], times=[0.0, 0.2, 0.1])
    with pytest.raises(MessageError) as err:
        joint_trajectory_to_arrays(back, NAMES, time_order='non_decreasing')
    assert err.value.reason == 'decreasing_time' and 'point 2' in str(err.value)
    with pytest.raises(ValueError):
        joint_trajectory_to_arrays(same, NAMES, time_order='any')


def test_negative_start_time_is_rejected():
    msg = _traj(NAMES, [[1, 2, 3]])
    msg.points[0].time_from_start = Duration(sec=-1, nanosec=0)
    with pytest.raises(MessageError) as err:
        joint_trajectory_to_arrays(msg, NAMES)
    assert err.value.reason == 'negative_time'


def test_building_with_inconsistent_shapes_raises():
    with pytest.raises(ValueError):
        arrays_to_joint_trajectory(NAMES, [0.0, 1.0], positions=np.zeros((2, 2)))
    with pytest.raises(ValueError):
        arrays_to_joint_trajectory(NAMES, [0.0, float('nan')], positions=np.zeros((2, 3)))
    with pytest.raises(ValueError):
        joint_trajectory_to_arrays(_traj(NAMES, [[1, 2, 3]]), NAMES, require=('speed',))


def test_set_effort_fills_points_in_the_message_order():
    msg = _traj(['c', 'a', 'b'], [[3, 1, 2], [30, 10, 20]])
    # columns a, b, c
    out = set_effort(msg, NAMES, np.array([[1.0, 2.0, 3.0], [10.0, 20.0, 30.0]]))
    assert out is msg
    assert [list(p.effort) for p in msg.points] == [[3.0, 1.0, 2.0], [30.0, 10.0, 20.0]]
    np.testing.assert_array_equal(joint_trajectory_to_arrays(
        msg, NAMES, require=('effort',)).effort,
                                  [[1, 2, 3], [10, 20, 30]])
    with pytest.raises(ValueError):
        set_effort(msg, NAMES, np.zeros((3, 3)))
    with pytest.raises(MessageError):
        set_effort(msg, ['a', 'b', 'x'], np.zeros((2, 3)))
