"""The IK failure type and its machine-readable reasons (no rclpy, no numerics)."""
from __future__ import annotations

import math

import numpy as np

__all__ = ['REASONS', 'UnreachableError']

#: Machine-readable failure reasons of `UnreachableError.reason`.
REASONS = ('out_of_reach', 'inside_core', 'joint_limits', 'non_finite', 'bad_shape')


class UnreachableError(ValueError):
    """
    No in-limit configuration reaches the target (or the target is not a finite 3-vector).

    reason: one of REASONS —
        'out_of_reach'  farther than the four bend links (4 L) from every P_R2;
        'inside_core'   closer to P_R2 than the folded chain can come within the bend limits;
        'joint_limits'  within reach, but every configuration reaching it violates a limit;
        'non_finite'    NaN or infinite coordinates;
        'bad_shape'     not a 3-vector.
    distance_to_workspace_m: distance (m) from the target to the nearest point the robot
        reaches within its limits (nan for 'non_finite' / 'bad_shape').
    nearest_point: (3,) that nearest reachable point in base_link (None for bad input).
    nearest_q: (6,) an in-limit configuration reaching nearest_point (None for bad input).
    """

    def __init__(self, reason: str, message: str, distance_to_workspace_m: float = math.nan,
                 nearest_point: np.ndarray | None = None, nearest_q: np.ndarray | None = None):
        super().__init__(message)
        if reason not in REASONS:
            raise ValueError(f'unknown reason {reason!r}')
        self.reason = reason
        self.distance_to_workspace_m = float(distance_to_workspace_m)
        self.nearest_point = (None if nearest_point is None
                              else np.array(nearest_point, dtype=float))
        self.nearest_q = None if nearest_q is None else np.array(nearest_q, dtype=float)
