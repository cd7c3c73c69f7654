"""
sensor_msgs/JointState <-> numpy arrays ordered by a caller's joint names.

Joints are always matched by name, never by position in the message.
"""
from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np
from sensor_msgs.msg import JointState

from .errors import MessageError
from .stamps import ns_to_time


class JointArrays(NamedTuple):
    """Position, velocity and effort ordered as the caller's names; None where absent."""

    position: np.ndarray | None
    velocity: np.ndarray | None
    effort: np.ndarray | None


def order_by_name(names: Sequence[str], wanted: Sequence[str]) -> np.ndarray:
    """
    Index array `idx` with names[idx[k]] == wanted[k].

    Raises MessageError if a name is unknown, missing or duplicated.
    """
    names = list(names)
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise MessageError('duplicate_joint', f'joint names appear more than once: {dup}')
    unknown = [n for n in names if n not in wanted]
    if unknown:
        raise MessageError('unknown_joint',
                           f'unknown joint names {unknown}; expected {list(wanted)}')
    missing = [n for n in wanted if n not in names]
    if missing:
        raise MessageError('missing_joint',
                           f'missing joints {missing}; expected all of {list(wanted)}')
    return np.array([names.index(n) for n in wanted], dtype=int)


def _field(
        msg: JointState, field: str, idx: np.ndarray, n: int, required: bool) -> np.ndarray | None:
    values = np.asarray(getattr(msg, field), dtype=float)
    if values.size == 0:
        if required:
            raise MessageError('missing_field', f'JointState.{field} is empty but required')
        return None
    if values.size != n:
        raise MessageError('length_mismatch',
                           f'JointState.{field} has {values.size} values for {n} names')
    if not np.all(np.isfinite(values)):
        raise MessageError('non_finite', f'JointState.{field} contains NaN or infinite values')
    return values[idx]


def joint_state_to_arrays(msg: JointState, wanted: Sequence[str],
                          require: Sequence[str] = ('position',)) -> JointArrays:
    """
    Arrays ordered as `wanted` from a JointState.

    Fields named in `require` must be present; the others may be empty (then None). Raises
    MessageError on bad input.
    """
    idx = order_by_name(msg.name, wanted)
    n = len(msg.name)
    return JointArrays(*(_field(msg, f, idx, n, f in require)
                         for f in ('position', 'velocity', 'effort')))


def arrays_to_joint_state(names: Sequence[str], position, velocity=None, effort=None,
                          stamp_ns: int = 0, frame_id: str = '') -> JointState:
    """Return a JointState with the given names and arrays (SI units), stamped at stamp_ns."""
    msg = JointState()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = frame_id
    msg.name = list(names)
    for field, values in (('position', position), ('velocity', velocity), ('effort', effort)):
        if values is not None:
            values = [float(v) for v in values]
            if len(values) != len(names):
                raise ValueError(f'{field} has {len(values)} values for {len(names)} names')
            setattr(msg, field, values)
    return msg
