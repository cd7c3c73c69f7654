"""
Sample times of a motion for a JointTrajectory message (no rclpy).

Sampling keeps every via time and piece boundary of a motion (its marks) and drops grid
times closer than dt / 4 to them, so that nanosecond stamps stay evenly meaningful. Times in
s; positions in m (insertion) or rad.
"""
from __future__ import annotations

import numpy as np
from snake_description.types import SampledTrajectory

from ..timing import MIN_SPACING


def sample_times(duration: float, dt: float, marks: np.ndarray) -> np.ndarray:
    """
    Return every dt s from 0 and the `marks` (s, within [0, duration]), increasing.

    Grid times closer than dt / 4 to a mark are dropped, marks closer than MIN_SPACING
    merged. In a message the times are whole nanoseconds: two samples of a moving motion a
    few microseconds apart would make its finite-difference velocities and accelerations
    (what a subscriber checks) wrong by far more than their real change; dt / 4 keeps that
    rounding below 1e-6 of the velocity for dt >= 2 ms.
    """
    if dt <= 0:
        raise ValueError(f'dt must be positive, got {dt}')
    marks = np.unique(np.clip(np.asarray(marks, dtype=float), 0.0, duration))
    grid = np.arange(0.0, duration, dt)
    if marks.size > 1:
        i = np.clip(np.searchsorted(marks, grid), 1, marks.size - 1)
    else:
        i = np.zeros(grid.size, int)
    near = np.minimum(np.abs(grid - marks[i]), np.abs(grid - marks[np.maximum(i - 1, 0)]))
    t = np.unique(np.concatenate([grid[near >= 0.25 * dt], marks]))
    # marks within MIN_SPACING of the next one would round onto the same nanosecond in a
    # message: keep the later one (so the end stays), as Trajectory.sample does
    return t[np.append(np.diff(t) >= MIN_SPACING, True)]


def sampled(motion, dt: float) -> SampledTrajectory:
    """Return `motion` (a motion.Motion) at sample_times(duration, dt, its marks())."""
    t = sample_times(motion.duration, dt, motion.marks())
    q, qd, qdd = motion.evaluate(t)
    return SampledTrajectory(motion.joint_names, t, q, qd, qdd)
