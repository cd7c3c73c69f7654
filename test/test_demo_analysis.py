"""The demo report's reading of a recording, on inputs the recording did not choose."""

import math

from demo.analysis import via_indices
import numpy as np


def test_a_closed_path_starting_at_its_last_via_point_maps_each_via_point_in_order():
    """Regression: Table 2's last row took the start sample (t = 0) of a closed circle."""
    n = 20
    angles = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    via = np.stack([np.cos(angles), np.sin(angles), np.zeros(n)], axis=1) * 0.03
    # samples: start at the last via-point, then pass via-points 0, 1, ..., n - 1 in order
    s = np.linspace(angles[-1] - 2.0 * math.pi, angles[-1], 20 * n + 1)
    tips = np.stack([np.cos(s), np.sin(s), np.zeros_like(s)], axis=1) * 0.03
    index = via_indices(tips, via)
    assert index[-1] == len(s) - 1
    assert np.all(np.diff(index) > 0)
    assert np.allclose(tips[index], via, atol=1e-12)
