"""SampledTrajectory: validated shapes, read-only private copies."""
import numpy as np
import pytest
from snake_description.types import SampledTrajectory

NAMES = ('a', 'b')


def _arrays(N=3, n=2):
    t = np.linspace(0.0, 1.0, N)
    q = np.arange(N * n, dtype=float).reshape(N, n)
    return t, q, 2 * q, 3 * q


def test_fields_are_read_only_copies():
    t, q, qd, qdd = _arrays()
    traj = SampledTrajectory(list(NAMES), t, q, qd, qdd)
    assert (traj.joint_names == NAMES and traj.n_points == 3 and traj.n_joints == 2
            and traj.duration == 1.0)
    q[0, 0] = 99.0  # the caller's array is not shared
    assert traj.q[0, 0] == 0.0
    for a in (traj.t, traj.q, traj.qd, traj.qdd):
        with pytest.raises(ValueError):
            a[0] = 1.0
    with pytest.raises(AttributeError):
        traj.t = t


@pytest.mark.parametrize('change', [
    {'q': np.zeros((3, 3))},
    {'qd': np.zeros((2, 2))},
    {'qdd': np.zeros(6)},
    {'t': np.array([0.0, 0.5, 0.5])},
    {'t': np.array([0.0, 1.0, 0.5])},
    {'t': np.zeros((3, 1))},
    {'t': np.array([])},
    {'q': np.array([[0.0, np.nan]] * 3)},
    {'qd': np.array([[0.0, np.inf]] * 3)},
    {'joint_names': ('a', 'a')},
    {'joint_names': ()},
])
def test_bad_shapes_and_values_raise(change):
    t, q, qd, qdd = _arrays()
    kwargs = {'joint_names': NAMES, 't': t, 'q': q, 'qd': qd, 'qdd': qdd}
    kwargs.update(change)
    with pytest.raises(ValueError):
        SampledTrajectory(**kwargs)
