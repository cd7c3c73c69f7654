"""
The paper's benchmark path (Section 4, Eq. 26), from config/paper_circle.yaml.

p(t) = c + r * (cos t, sin t * cos(tilt), sin t * sin(tilt)), t = 2*pi*k/n, k = 0..n-1,
in base_link (m). The paper runs n = 100, 10 and 20 (`paper_cases()`).
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import yaml


@lru_cache(maxsize=1)
def _circle() -> dict:
    path = Path(__file__).resolve().parent.parent / 'config' / 'paper_circle.yaml'
    try:
        from ament_index_python.packages import get_package_share_directory
        shared = (Path(get_package_share_directory('snake_description')) / 'config'
                  / 'paper_circle.yaml')
        path = shared if shared.is_file() else path
    except (ImportError, LookupError, ValueError):
        pass
    with open(path, encoding='utf-8') as f:
        return yaml.safe_load(f)


def paper_circle(n: int) -> np.ndarray:
    """Return `n` equally spaced points of the paper circle in base_link (m), shape (n, 3)."""
    if int(n) < 1:
        raise ValueError(f'the circle needs at least one point, got n={n}')
    c = _circle()
    t = 2 * np.pi * np.arange(int(n)) / int(n)
    tilt = c['tilt_about_x']
    offsets = np.stack([np.cos(t), np.sin(t) * np.cos(tilt), np.sin(t) * np.sin(tilt)], axis=1)
    return np.asarray(c['centre'], dtype=float) + c['radius'] * offsets


def paper_cases() -> tuple[int, ...]:
    """Return the via-point counts of the paper's three trials."""
    return tuple(int(n) for n in _circle()['cases'])
