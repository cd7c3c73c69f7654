"""pchip.Pchip against scipy's PchipInterpolator: the same bits, on data chosen to break it."""
import zlib

import numpy as np
import pytest
from scipy.interpolate import PchipInterpolator
from snake_planner.pchip import Pchip


def data(kind: str, rng: np.random.Generator):
    """Return knots (m,) and values (m, 6) of one kind, m in [3, 40) (2 is the linear case)."""
    m = int(rng.integers(3, 40))
    x = np.cumsum(rng.uniform(1e-4, 1e-2, m)) * rng.choice([1.0, 1e-3])
    if kind == 'random':
        y = rng.normal(size=(m, 6))
    elif kind == 'walk':
        y = np.cumsum(rng.normal(size=(m, 6)), axis=0)
    elif kind == 'flats':   # equal neighbours: zero slopes and sign changes
        y = np.round(rng.normal(size=(m, 6)), 1)
    elif kind == 'monotone_with_a_repeat':
        y = np.cumsum(rng.uniform(0.0, 1e-3, (m, 6)), axis=0) * rng.choice([-1.0, 1.0], 6)
        y[rng.integers(m)] = y[0]
    elif kind == 'signed_zeros':
        y = rng.choice([-0.0, 0.0, 1e-300, -1e-300, 1.0], size=(m, 6))
    else:
        raise ValueError(kind)
    return x, y


@pytest.mark.parametrize(
    'kind', ['random', 'walk', 'flats', 'monotone_with_a_repeat', 'signed_zeros'])
def test_values_are_bit_equal_to_scipys_at_knots_inside_and_at_the_ends(kind):
    rng = np.random.default_rng(zlib.crc32(kind.encode()))
    for _ in range(400):
        x, y = data(kind, rng)
        ours, scipys = Pchip(x, y), PchipInterpolator(x, y, axis=0)
        assert ours.c.tobytes() == scipys.c.tobytes()
        S = np.concatenate([x, rng.uniform(x[0], x[-1], 60), [x[0], x[-1]]])
        assert ours(S).tobytes() == scipys(S).tobytes()
        for s in (x[0], x[-1], float(S[-3])):
            assert ours(s).shape == (6,)
            assert ours(s).tobytes() == scipys(s).tobytes()


def test_two_knots_are_the_straight_line():
    ours = Pchip([0.0, 2.0], [[0.0, 1.0], [4.0, -1.0]])
    assert ours(np.array([0.0, 0.5, 2.0])).tolist() == [[0.0, 1.0], [1.0, 0.5], [4.0, -1.0]]


def test_monotone_data_stay_monotone_and_inside_their_range():
    rng = np.random.default_rng(7)
    x = np.cumsum(rng.uniform(0.1, 1.0, 12))
    y = np.cumsum(rng.uniform(0.0, 1.0, (12, 3)), axis=0)
    v = Pchip(x, y)(np.linspace(x[0], x[-1], 2001))
    assert np.all(np.diff(v, axis=0) >= 0.0)
    assert np.all(v >= y[0]) and np.all(v <= y[-1])


@pytest.mark.parametrize('x, y', [([0.0, 1.0, 2.0], [1.0, 2.0, 3.0]),     # 1-D values
                                  ([0.0, 1.0, 1.0], [[0.0], [1.0], [2.0]]),   # repeated knot
                                  ([0.0], [[1.0]]),
                                  ([0.0, 1.0], [[0.0], [1.0], [2.0]])])
def test_bad_knots_or_values_are_a_value_error(x, y):
    with pytest.raises(ValueError, match='Pchip needs'):
        Pchip(x, y)
