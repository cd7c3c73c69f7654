"""The IK answers as values: one target (IkSolution), a batch (BatchSolution). No rclpy."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ['IkSolution', 'BatchSolution']


class IkSolution(NamedTuple):
    """
    One IK answer.

    q (6,) ordered as model.joint_names; branch, elbows, h (m) and insertion (m) name its family
    member; error_m = |FK(q) - target| (m); method 'geometric' (a family member) or 'dls'
    (damped-least-squares refinement, used only when no family member is inside the limits; then h
    is nan); cost the policy's objective.

    A frozen value (a NamedTuple: made in well under a microsecond, as the per-call budget
    of a compiled solve asks).
    """

    q: np.ndarray
    branch: int
    elbows: tuple[int, int]
    h: float
    insertion: float
    error_m: float
    method: str = 'geometric'
    cost: float = 0.0


class BatchSolution(NamedTuple):
    """
    solve_batch's answer, one row per target.

    solve_batch's answer, row i for target i: q (N, 6), branch (N,), elbows (N, 2),
    h (N,), insertion (N,), error_m (N,), method (N,) str ('geometric', 'dls' or '' where
    the row failed; a numpy str array on the compiled path), ok (N,) bool; errors (N,) holds
    the UnreachableError of a failed row (None where ok).
    """

    q: np.ndarray
    branch: np.ndarray
    elbows: np.ndarray
    h: np.ndarray
    insertion: np.ndarray
    error_m: np.ndarray
    method: np.ndarray
    ok: np.ndarray
    errors: list
