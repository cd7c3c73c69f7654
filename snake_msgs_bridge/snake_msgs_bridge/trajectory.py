"""
trajectory_msgs/JointTrajectory <-> numpy arrays ordered by a caller's joint names.

A trajectory of N points over n joints becomes `times` (N,) in seconds (from each point's
`time_from_start`) and `positions`, `velocities`, `accelerations`, `effort` of shape (N, n)
in SI units (m, rad, m/s, rad/s, ..., N or N*m), columns ordered as the caller's names.
A field is None when every point leaves it empty; a field filled in some points but not
others, or with the wrong number of values, is an error. Joints are matched by name.
"""
from __future__ import annotations

from array import array
from typing import NamedTuple, Sequence

from builtin_interfaces.msg import Duration
import numpy as np
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from .cdr_trajectory import checked_columns
from .errors import MessageError
from .joint_state import order_by_name
from .stamps import NS_PER_S, ns_to_time

FIELDS = ('positions', 'velocities', 'accelerations', 'effort')
TIME_ORDERS = ('increasing', 'non_decreasing')


class TrajectoryArrays(NamedTuple):
    """times (N,) s; positions, velocities, accelerations, effort (N, n) or None."""

    times: np.ndarray
    positions: np.ndarray | None
    velocities: np.ndarray | None
    accelerations: np.ndarray | None
    effort: np.ndarray | None


def duration_to_s(d: Duration) -> float:
    """Seconds of a builtin_interfaces/Duration."""
    return int(d.sec) + int(d.nanosec) * 1e-9


def s_to_duration(t: float) -> Duration:
    """Duration for t seconds (rounded to the nanosecond)."""
    ns = int(round(float(t) * NS_PER_S))
    return Duration(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def _field(
        lengths, values, field: str, idx: np.ndarray, n: int, required: bool) -> np.ndarray | None:
    """
    Return the (N, n) values of `field` in the caller's order.

    Return the (N, n) values of `field` in the caller's order, from the points' value counts
    `lengths` (N,) and `values()`, which gives them as an (N, n) array once they are checked.
    """
    lengths = np.asarray(lengths, dtype=np.int64)
    if not lengths.any():
        if required:
            raise MessageError(
                'missing_field',
                f'JointTrajectoryPoint.{field} is empty in every point but required')
        return None
    bad = np.flatnonzero(lengths != n)
    if bad.size:
        k = int(bad[0])
        raise MessageError('length_mismatch',
                           f'point {k} has {lengths[k]} {field} for {n} joint names '
                           f'(fill {field} in every point or in none)')
    values = values().reshape(len(lengths), n)
    if not np.all(np.isfinite(values)):
        k = int(np.argwhere(~np.isfinite(values))[0, 0])
        raise MessageError('non_finite', f'point {k}: {field} contains NaN or infinite values')
    return values[:, idx]


def joint_trajectory_to_arrays(msg: JointTrajectory, wanted: Sequence[str],
                               require: Sequence[str] = ('positions',),
                               time_order: str = 'increasing') -> TrajectoryArrays:
    """
    Arrays ordered as `wanted` from a JointTrajectory (or a cdr_trajectory.TrajectoryView).

    Fields named in `require` (of 'positions', 'velocities', 'accelerations', 'effort')
    must be filled in every point. `time_order` 'increasing' (a motion) needs every
    time_from_start after the one before; 'non_decreasing' (a set of states, e.g. a torque
    query, where time plays no part: all times 0 is the natural way to send one) allows
    equal times and refuses only a time earlier than the one before. Raises MessageError with
    reason 'unknown_joint', 'missing_joint', 'duplicate_joint', 'empty_trajectory',
    'missing_field', 'length_mismatch', 'non_finite', 'negative_time',
    'non_increasing_time' (increasing order) or 'decreasing_time' (non_decreasing order).
    """
    unknown = [f for f in require if f not in FIELDS]
    if unknown:
        raise ValueError(f'unknown trajectory fields {unknown}; fields are {list(FIELDS)}')
    if time_order not in TIME_ORDERS:
        raise ValueError(f'time_order {time_order!r} is not one of {TIME_ORDERS}')
    idx = order_by_name(msg.joint_names, wanted)
    if hasattr(msg, 'columns'):   # a decoded CDR message (cdr_trajectory.TrajectoryView): in bulk
        times, columns = msg.columns()
    else:
        times, columns = _columns(msg.points)
    if len(times) == 0:
        raise MessageError('empty_trajectory', 'the trajectory has no points')
    if times[0] < 0:
        raise MessageError('negative_time', f'point 0 has time_from_start {times[0]} s < 0')
    steps = np.diff(times)
    strict = time_order == 'increasing'
    bad = steps <= 0 if strict else steps < 0
    if np.any(bad):
        k = int(np.argmax(bad)) + 1
        if strict:
            raise MessageError('non_increasing_time',
                               f'point {k} has time_from_start {times[k]} s, not after point '
                               f'{k - 1} ({times[k - 1]} s); times must increase strictly')
        raise MessageError('decreasing_time',
                           f'point {k} has time_from_start {times[k]} s, before point {k - 1} '
                           f'({times[k - 1]} s); times may repeat (all 0 for a set of states) '
                           'but not go backwards')
    n = len(msg.joint_names)
    return TrajectoryArrays(times, *(_field(*columns[f], f, idx, n, f in require) for f in FIELDS))


def _columns(points) -> tuple[np.ndarray, dict]:
    """(Time (N,) s, {field: (value counts per point, values() -> (N, m))}) of message points."""
    def values(field):
        return lambda: np.array([np.asarray(getattr(p, field), dtype=float) for p in points])
    times = np.array([duration_to_s(p.time_from_start) for p in points])
    return times, {f: ([len(getattr(p, f)) for p in points], values(f)) for f in FIELDS}


def arrays_to_joint_trajectory(names: Sequence[str], times, positions=None, velocities=None,
                               accelerations=None, effort=None, stamp_ns: int = 0,
                               frame_id: str = '') -> JointTrajectory:
    """
    Return a JointTrajectory with the given joint names, times (N,) s and (N, n) arrays (SI).

    Fields left None stay empty in every point. Raises ValueError on inconsistent shapes.
    """
    times, given = checked_columns(
        names, times, dict(zip(FIELDS, (positions, velocities, accelerations, effort))))
    count = times.size
    # array('d') rows: the messages' fast path
    columns = {field: [array('d', row.tobytes()) for row in values]
               for field, values in given.items()}
    msg = JointTrajectory()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = frame_id
    msg.joint_names = list(names)
    points = []
    for k in range(count):
        point = JointTrajectoryPoint(time_from_start=s_to_duration(times[k]))
        for field, rows in columns.items():
            setattr(point, field, rows[k])
        points.append(point)
    msg.points = points
    return msg


def set_effort(msg: JointTrajectory, wanted: Sequence[str], effort) -> JointTrajectory:
    """
    Fill every point's `effort` of `msg` in place; return msg.

    Fill every point's `effort` of `msg` in place from (N, n) values whose columns follow `wanted`
    (reordered to the message's joint_names); returns msg. Raises MessageError as
    joint_trajectory_to_arrays does for bad names, ValueError on a shape mismatch.
    """
    idx = order_by_name(msg.joint_names, wanted)  # message column idx[k] holds wanted[k]
    effort = np.asarray(effort, dtype=float)
    if effort.shape != (len(msg.points), len(wanted)):
        raise ValueError(f'effort has shape {effort.shape}; expected ({len(msg.points)}, '
                         f'{len(wanted)})')
    columns = np.empty_like(effort)
    columns[:, idx] = effort
    for point, row in zip(msg.points, columns):
        point.effort = array('d', row.tobytes())
    return msg
