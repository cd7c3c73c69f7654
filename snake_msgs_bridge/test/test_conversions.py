"""Bridge conversions without rclpy.init: joint matching by name, stamps, geometry."""
import numpy as np
import pytest
from sensor_msgs.msg import JointState
from snake_msgs_bridge.errors import MessageError
from snake_msgs_bridge.geometry import (matrix_to_pose, matrix_to_quaternion, pose_to_matrix,
                                        quaternion_to_matrix)
from snake_msgs_bridge.joint_state import arrays_to_joint_state, joint_state_to_arrays
from snake_msgs_bridge.stamps import ns_to_time, time_to_ns

NAMES = ['a', 'b', 'c']


def test_joint_state_round_trip_and_reordering():
    msg = arrays_to_joint_state(NAMES, [1.0, 2.0, 3.0], velocity=[4.0, 5.0, 6.0],
                                stamp_ns=1_500_000_001)
    assert time_to_ns(msg.header.stamp) == 1_500_000_001
    out = joint_state_to_arrays(msg, ['c', 'a', 'b'])
    np.testing.assert_array_equal(out.position, [3.0, 1.0, 2.0])
    np.testing.assert_array_equal(out.velocity, [6.0, 4.0, 5.0])
    assert out.effort is None


@pytest.mark.parametrize('names, position, reason', [
    (['a', 'b', 'x'], [1, 2, 3], 'unknown_joint'),
    (['a', 'b'], [1, 2], 'missing_joint'),
    (['a', 'a', 'b', 'c'], [1, 2, 3, 4], 'duplicate_joint'),
    (['a', 'b', 'c'], [1, 2], 'length_mismatch'),
    (['a', 'b', 'c'], [1, float('nan'), 3], 'non_finite'),
    (['a', 'b', 'c'], [1, float('inf'), 3], 'non_finite'),
    (['a', 'b', 'c'], [], 'missing_field'),
])
def test_bad_joint_states_raise_with_reason(names, position, reason):
    msg = JointState(name=names, position=[float(p) for p in position])
    with pytest.raises(MessageError) as err:
        joint_state_to_arrays(msg, NAMES)
    assert err.value.reason == reason


def test_stamps():
    assert time_to_ns(ns_to_time(0)) == 0
    assert time_to_ns(ns_to_time(123_456_789_012)) == 123_456_789_012
    with pytest.raises(ValueError):
        ns_to_time(-1)


def test_quaternion_round_trip_random_rotations():
    rng = np.random.default_rng(1)
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        R = quaternion_to_matrix(q)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        q2 = matrix_to_quaternion(R)
        assert min(np.abs(q2 - q).max(), np.abs(q2 + q).max()) < 1e-12
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, rng.normal(size=3)
        np.testing.assert_allclose(pose_to_matrix(matrix_to_pose(T)), T, atol=1e-12)


def test_zero_quaternion_rejected():
    with pytest.raises(MessageError) as err:
        quaternion_to_matrix([0, 0, 0, 0])
    assert err.value.reason == 'bad_orientation'


def test_status_round_trip():
    from snake_msgs_bridge.diagnostics import ERROR, make_status, status_level, status_values
    from snake_msgs_bridge.stamps import time_to_ns
    array = make_status('ik_node', 12_000_000_001, ERROR, 'target out of reach', 'unreachable',
                        {'distance_to_workspace_m': 0.0125, 'elbows': (1, -1)})
    assert status_level(array) == ERROR
    assert time_to_ns(array.header.stamp) == 12_000_000_001
    assert status_values(array) == {'reason': 'unreachable', 'distance_to_workspace_m': '0.0125',
                                    'elbows': '1,-1'}
