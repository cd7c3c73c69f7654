# noqa: A005 (snake_description.types is public API; absolute imports keep stdlib types)
"""Small value types shared by the packages: frozen dataclasses of read-only numpy arrays, SI."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _readonly(name: str, values, shape: tuple[int, ...]) -> np.ndarray:
    a = np.array(values, dtype=float)  # always a private copy
    if a.shape != shape:
        raise ValueError(f'{name} has shape {a.shape}; expected {shape}')
    if not np.all(np.isfinite(a)):
        raise ValueError(f'{name} contains NaN or infinite values')
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class SampledTrajectory:
    """
    A joint trajectory sampled at N instants.

    joint_names: the n joint names, the column order of q, qd, qdd.
    t: (N,) strictly increasing sample times (s), N >= 1.
    q, qd, qdd: (N, n) positions (m or rad), velocities (m/s or rad/s) and accelerations
        (m/s^2 or rad/s^2) at those times.
    The arrays are private read-only copies; construction raises ValueError on bad shapes,
    NaN/inf, duplicate names or non-increasing times.
    """

    joint_names: tuple[str, ...]
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray

    def __post_init__(self):
        names = tuple(str(n) for n in self.joint_names)
        if not names or len(set(names)) != len(names):
            raise ValueError(f'joint_names must be non-empty and unique, got {list(names)}')
        t = np.asarray(self.t, dtype=float)
        if t.ndim != 1 or t.size == 0:
            raise ValueError(f't must be a non-empty 1-D array, got shape {t.shape}')
        t = _readonly('t', t, t.shape)
        if np.any(np.diff(t) <= 0):
            raise ValueError('t must increase strictly')
        shape = (t.size, len(names))
        object.__setattr__(self, 'joint_names', names)
        object.__setattr__(self, 't', t)
        for field in ('q', 'qd', 'qdd'):
            object.__setattr__(self, field, _readonly(field, getattr(self, field), shape))

    @property
    def n_points(self) -> int:
        return self.t.size

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def duration(self) -> float:
        """t[-1] - t[0] (s)."""
        return float(self.t[-1] - self.t[0])
