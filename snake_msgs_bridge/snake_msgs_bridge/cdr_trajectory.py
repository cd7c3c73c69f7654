"""
trajectory_msgs/JointTrajectory in CDR, straight to and from numpy (no rclpy).

rclpy turns a 100-point JointTrajectory into 100 Python point messages and back, which
takes 1-2 ms each way on the 2-core test machine: most of a torque query's time in
torque_node. A node that takes the request raw (serialized) reads it here into a view
with the message's field names (header.stamp.sec/.nanosec, header.frame_id, joint_names,
points[k].positions/velocities/accelerations/effort as float64 numpy arrays,
points[k].time_from_start.sec/.nanosec), which snake_msgs_bridge.trajectory's
joint_trajectory_to_arrays reads like the message, and writes its answer the same way.

Format: the ROS 2 CDR of the middleware (XCDR1 plain CDR, OMG DDS-XTypes 7.4.3): a
4-byte encapsulation header (0x00 0x01: little endian, 0x00 0x00: big endian), then the
fields in order, each primitive aligned to its size (at most 8) counted from the end of
that header; a string is a uint32 length (with its NUL) and the bytes, a sequence a
uint32 count and its elements.
"""

from __future__ import annotations

import struct
from typing import Sequence

import numpy as np

from .errors import MessageError

POINT_FIELDS = ('positions', 'velocities', 'accelerations', 'effort')


class Stamp:
    """A builtin_interfaces Time or Duration: sec (s), nanosec (ns)."""

    __slots__ = ('sec', 'nanosec')

    def __init__(self, sec: int, nanosec: int):
        self.sec, self.nanosec = sec, nanosec


class Header:
    """std_msgs/Header: stamp (Stamp), frame_id."""

    __slots__ = ('stamp', 'frame_id')

    def __init__(self, stamp: Stamp, frame_id: str):
        self.stamp, self.frame_id = stamp, frame_id


class Point:
    """trajectory_msgs/JointTrajectoryPoint: float64 arrays (SI units) and time_from_start."""

    __slots__ = POINT_FIELDS + ('time_from_start',)


class TrajectoryView:
    """
    A decoded JointTrajectory: header, joint_names, and its points in bulk.

    times (N,) s; lengths[field] (N,) value counts per point; values[field] (N, m) float64
    when every point holds the same count m, else a list of N arrays. `points` builds the
    per-point objects (as the message has them) on demand.
    """

    __slots__ = ('header', 'joint_names', 'sec', 'nanosec', 'lengths', 'values')

    @property
    def n_points(self) -> int:
        return len(self.sec)

    def columns(self):
        """
        Return (times (N,) s, {field: (lengths (N,), values() -> (N, m) float64)}).

        What snake_msgs_bridge.trajectory.joint_trajectory_to_arrays reads from a view.
        """
        def get(field):
            v = self.values[field]
            return lambda: v if isinstance(v, np.ndarray) else np.array(v, dtype=float)
        times = self.sec.astype(float) + self.nanosec.astype(float) * 1e-9
        return times, {f: (self.lengths[f], get(f)) for f in POINT_FIELDS}

    @property
    def points(self) -> list:
        out = []
        for k in range(len(self.sec)):
            point = Point()
            for f in POINT_FIELDS:
                setattr(point, f, np.asarray(self.values[f][k], dtype=float))
            point.time_from_start = Stamp(int(self.sec[k]), int(self.nanosec[k]))
            out.append(point)
        return out


class _Reader:

    def __init__(self, raw: bytes):
        if len(raw) < 4 or raw[0] != 0 or raw[1] not in (0, 1):
            raise MessageError('bad_cdr', 'not a plain CDR message (encapsulation header)')
        self.raw, self.pos = memoryview(raw), 4
        self.endian = '<' if raw[1] == 1 else '>'
        self.u32 = struct.Struct(self.endian + 'I')
        self.time = struct.Struct(self.endian + 'iI')

    def align(self, size: int) -> None:
        self.pos += -(self.pos - 4) % size

    def count(self) -> int:
        self.align(4)
        (n,) = self.u32.unpack_from(self.raw, self.pos)
        self.pos += 4
        if n > len(self.raw) - self.pos:
            raise MessageError('bad_cdr', f'a length of {n} runs past the end of the message')
        return n

    def string(self) -> str:
        n = self.count()
        data = bytes(self.raw[self.pos:self.pos + n])
        self.pos += n
        return data[:-1].decode('utf-8', errors='replace') if n else ''

    def stamp(self) -> tuple[int, int]:
        self.align(4)
        sec, nanosec = self.time.unpack_from(self.raw, self.pos)
        self.pos += 8
        return sec, nanosec

    def point(self) -> tuple[list, list, list, int]:
        """
        Walk one JointTrajectoryPoint.

        (counts, offsets of the counts, offsets of the doubles, offset of time_from_start), offsets
        in bytes from the buffer's start.
        """
        counts, at, starts = [], [], []
        for _ in POINT_FIELDS:
            self.align(4)
            at.append(self.pos)
            n = self.count()
            if n:
                self.align(8)
            counts.append(n)
            starts.append(self.pos)
            self.pos += 8 * n
            if self.pos > len(self.raw):
                raise MessageError('bad_cdr', 'the message ends inside a point')
        self.align(4)
        time_at = self.pos
        self.pos += 8
        if self.pos > len(self.raw):
            raise MessageError('bad_cdr', 'the message ends inside a point')
        return counts, at, starts, time_at


def _layout(reader: _Reader, n_points: int, words: np.ndarray):
    """
    Return the points' counts (N, 4) and offsets of counts, doubles (N, 4) and times (N,).

    Offsets in bytes from the buffer's start. The first point is walked; the others are
    predicted from its counts (_uniform_layout) and the prediction checked against the
    counts in the buffer; else every point is walked.
    """
    if n_points == 0:
        empty = np.zeros((0, len(POINT_FIELDS)), dtype=np.int64)
        return empty, empty, empty, np.zeros(0, dtype=np.int64)
    start = reader.pos
    first = reader.point()
    at, starts, time_at, end = _uniform_layout(start - 4, first[0], n_points)
    counts = np.broadcast_to(np.array(first[0], dtype=np.int64), at.shape)
    if end + 4 <= len(reader.raw) and np.array_equal(words[(at + 4) // 4], counts):
        reader.pos = end + 4
        return counts, at + 4, starts + 4, time_at + 4
    walked = [first] + [reader.point() for _ in range(n_points - 1)]
    return tuple(np.array([w[i] for w in walked], dtype=np.int64) for i in range(4))


def decode_joint_trajectory(raw: bytes) -> TrajectoryView:
    """
    Decode the JointTrajectory in `raw` (serialized CDR, as a raw subscription takes it).

    The values are gathered from one float64 view of the buffer at the points' offsets
    (see _layout). Raises MessageError 'bad_cdr' when the bytes do not hold a
    JointTrajectory.
    """
    reader = _Reader(raw)
    view = TrajectoryView()
    mem = reader.raw
    words = np.frombuffer(mem[:len(mem) // 4 * 4], np.dtype(reader.endian + 'u4'))
    try:
        sec, nanosec = reader.stamp()
        view.header = Header(Stamp(sec, nanosec), reader.string())
        view.joint_names = [reader.string() for _ in range(reader.count())]
        n_points = reader.count()
        counts, _, starts, time_at = _layout(reader, n_points, words)
    except struct.error as e:
        raise MessageError('bad_cdr', f'the message ends early or is malformed: {e}') from e
    # every double sits at an offset = 4 (mod 8): one view of the buffer holds them all
    doubles = np.frombuffer(mem[4:4 + (len(mem) - 4) // 8 * 8], np.dtype(reader.endian + 'f8'))
    view.sec = words[time_at // 4].astype(np.int64)
    view.sec = np.where(view.sec >= 2 ** 31, view.sec - 2 ** 32, view.sec)   # int32
    view.nanosec = words[time_at // 4 + 1].astype(np.int64)
    view.lengths, view.values = {}, {}
    for i, field in enumerate(POINT_FIELDS):
        c, first = counts[:, i], (starts[:, i] - 4) // 8
        view.lengths[field] = c
        if n_points and np.all(c == c[0]):
            view.values[field] = doubles[first[:, None] + np.arange(c[0])].astype(float)
        else:
            view.values[field] = [doubles[s:s + m].astype(float) for s, m in zip(first, c)]
    return view


class _Writer:

    def __init__(self):
        self.parts: list = [b'\x00\x01\x00\x00']   # little endian
        self.pos = 0   # from the end of the encapsulation header

    def pad(self, size: int) -> None:
        if (k := -self.pos % size):
            self.parts.append(bytes(k))
            self.pos += k

    def put(self, data: bytes) -> None:
        self.parts.append(data)
        self.pos += len(data)

    def u32(self, n: int) -> None:
        self.pad(4)
        self.put(struct.pack('<I', n))

    def string(self, text: str) -> None:
        data = text.encode('utf-8') + b'\x00'
        self.u32(len(data))
        self.put(data)

    def stamp(self, sec: int, nanosec: int) -> None:
        self.pad(4)
        self.put(struct.pack('<iI', sec, nanosec))

    def doubles(self, values) -> None:
        values = np.ascontiguousarray(values, dtype='<f8')
        self.u32(values.size)
        if values.size:
            self.pad(8)
            self.put(values.tobytes())


def _point_layout(pos: int, counts) -> tuple[list, list, int, int]:
    """
    Offsets (from the end of the encapsulation header) of one point written at `pos`.

    (count offsets, double offsets, time offset, end).
    """
    at, starts = [], []
    for n in counts:
        pos += -pos % 4
        at.append(pos)
        pos += 4
        if n:
            pos += -pos % 8
        starts.append(pos)
        pos += 8 * int(n)
    pos += -pos % 4
    return at, starts, pos, pos + 8


def _uniform_layout(pos: int, counts, n_points: int):
    """
    Lay out `n_points` points that all hold `counts` values, written from `pos`.

    Returns (count offsets (N, 4), double offsets (N, 4), time offsets (N,), end), offsets
    from the end of the encapsulation header. A point's layout depends only on its start's
    phase mod 8, so the points are walked until a phase repeats and the cycle is then
    repeated.
    """
    walked, phases = [], []
    while len(walked) < n_points and pos % 8 not in phases:
        phases.append(pos % 8)
        walked.append(_point_layout(pos, counts) + (pos,))
        pos = walked[-1][3]
    if len(walked) == n_points:
        cycle_from, cycle, period = n_points, 1, 0
    else:
        cycle_from = phases.index(pos % 8)
        cycle, period = len(walked) - cycle_from, pos - walked[cycle_from][4]
    k = np.arange(n_points)
    tail = np.maximum(k - cycle_from, 0)
    pick = np.where(k < cycle_from, k, cycle_from + tail % cycle)
    shift = (tail // cycle) * period
    at = np.array([w[0] for w in walked], dtype=np.int64)[pick] + shift[:, None]
    starts = np.array([w[1] for w in walked], dtype=np.int64)[pick] + shift[:, None]
    time_at = np.array([w[2] for w in walked], dtype=np.int64)[pick] + shift
    return at, starts, time_at, int(time_at[-1]) + 8


def _write_layout(pos: int, counts: np.ndarray):
    """
    Lay out the points written from `pos` with value counts `counts` (N, 4).

    Returns (count offsets (N, 4), double offsets (N, 4), time offsets (N,), end).
    """
    n_points = len(counts)
    if n_points and np.all(counts == counts[0]):
        return _uniform_layout(pos, counts[0], n_points)
    at, starts, time_at = [], [], []
    for k in range(n_points):
        a, s, t, pos = _point_layout(pos, counts[k])
        at.append(a)
        starts.append(s)
        time_at.append(t)
    shape = (n_points, len(POINT_FIELDS))
    return (np.array(at, dtype=np.int64).reshape(shape), np.array(starts,
                                                                  dtype=np.int64).reshape(shape),
            np.array(time_at, dtype=np.int64), pos)


def checked_columns(names: Sequence[str], times, columns: dict) -> tuple[np.ndarray, dict]:
    """
    Return (times (N,) s, {field: (N, len(names)) float64}) for a trajectory made of arrays.

    The check both ways of making one share (view_of_arrays here, and
    snake_msgs_bridge.trajectory.arrays_to_joint_trajectory): columns holds any of
    POINT_FIELDS, values None left out. Raises ValueError on non-finite times, an unknown
    field or a shape mismatch.
    """
    times = np.asarray(times, dtype=float).reshape(-1)
    if not np.all(np.isfinite(times)):
        raise ValueError('times contain NaN or infinite values')
    unknown = set(columns) - set(POINT_FIELDS)
    if unknown:
        raise ValueError(f'unknown fields {sorted(unknown)}; expected some of {POINT_FIELDS}')
    out = {}
    for field in POINT_FIELDS:
        if columns.get(field) is None:
            continue
        v = np.asarray(columns[field], dtype=float)
        if v.shape != (times.size, len(names)):
            raise ValueError(f'{field} has shape {v.shape}; expected ({times.size}, {len(names)})')
        out[field] = v
    return times, out


def view_of_arrays(names: Sequence[str], times, columns: dict, stamp_ns: int = 0,
                   frame_id: str = '') -> TrajectoryView:
    """
    Return a view of arrays to encode: the trajectory arrays_to_joint_trajectory would make.

    names: the joint names; times (N,) s from the start, each rounded to the nanosecond as
    snake_msgs_bridge.trajectory.s_to_duration rounds it; columns {field: (N, len(names))
    float64 values in SI units} for any of POINT_FIELDS (the others are empty in every
    point); stamp_ns: the header stamp (ns, non-negative). Encoded, it is the message's CDR,
    made in numpy: building the message takes rclpy 5 ms for 500 points on the 2-core test
    machine, and publishing it 1.3-2 ms more with the GIL held. Raises ValueError on
    non-finite times, a negative stamp, an unknown field or a shape mismatch.
    """
    times, given = checked_columns(names, times, columns)
    stamp_ns = int(stamp_ns)
    if stamp_ns < 0:
        raise ValueError(f'a ROS time cannot be negative ({stamp_ns} ns)')
    n_points, n = times.size, len(names)
    values, lengths = {}, {}
    for field in POINT_FIELDS:
        if field in given:
            values[field], lengths[field] = given[field], np.full(n_points, n, np.int64)
        else:
            values[field], lengths[field] = np.empty((n_points, 0)), np.zeros(n_points, np.int64)
    ns = np.rint(times * 1e9).astype(np.int64)   # round half to even, as round() does
    view = TrajectoryView()
    view.header = Header(Stamp(stamp_ns // 10**9, stamp_ns % 10**9), frame_id)
    view.joint_names = list(names)
    view.sec, view.nanosec = ns // 10**9, ns % 10**9
    view.lengths, view.values = lengths, values
    return view


def encode_joint_trajectory(view: TrajectoryView, effort: Sequence | None = None) -> bytes:
    """
    Encode the trajectory `view` as CDR bytes (little endian).

    Every point's effort is replaced by the rows of `effort` ((N, n), columns in
    `view.joint_names` order) if given. The layout (offsets of every count, value and time)
    is walked first; the values are then written through one float64 view of the buffer.
    """
    n_points = len(view.sec)
    values = dict(view.values)
    lengths = dict(view.lengths)
    if effort is not None:
        effort = np.asarray(effort, dtype=float)
        if effort.shape != (n_points, len(view.joint_names)):
            raise ValueError(f'effort has shape {effort.shape}; expected '
                             f'({n_points}, {len(view.joint_names)})')
        values['effort'] = effort
        lengths['effort'] = np.full(n_points, len(view.joint_names))
    head = _Writer()
    head.stamp(view.header.stamp.sec, view.header.stamp.nanosec)
    head.string(view.header.frame_id)
    head.u32(len(view.joint_names))
    for name in view.joint_names:
        head.string(name)
    head.u32(n_points)
    counts = np.stack([np.asarray(lengths[f], dtype=np.int64) for f in POINT_FIELDS], axis=1)
    at, starts, time_at, pos = _write_layout(head.pos, counts)
    buf = bytearray(4 + pos)
    prefix = b''.join(head.parts)
    buf[:len(prefix)] = prefix
    words = np.frombuffer(buf, '<u4')   # pos is a multiple of 4 (it ends with a time)
    words[(at + 4) // 4] = counts
    times = (time_at + 4) // 4
    words[times] = np.asarray(view.sec, dtype=np.int64).astype('<i4').view('<u4')
    words[times + 1] = np.asarray(view.nanosec, dtype=np.int64)
    doubles = np.frombuffer(memoryview(buf)[4:4 + pos // 8 * 8], '<f8')
    for i, field in enumerate(POINT_FIELDS):
        first = starts[:, i] // 8
        v = values[field]
        if isinstance(v, np.ndarray) and v.ndim == 2 and v.shape[1]:
            doubles[first[:, None] + np.arange(v.shape[1])] = v
        elif not isinstance(v, np.ndarray):
            for s0, row in zip(first, v):
                doubles[s0:s0 + len(row)] = row
    return bytes(buf)
