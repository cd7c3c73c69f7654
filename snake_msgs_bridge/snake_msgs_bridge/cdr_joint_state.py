"""
sensor_msgs/JointState in CDR, straight to and from numpy (no rclpy).

rclpy builds a Python JointState field by field for every message it takes and converts
one back for every message it publishes; at 100 Hz that is most of what a node following
or publishing /joint_states spends. A node that takes /joint_states raw (serialized) reads
it here into a view with the message's field names (header.stamp.sec/.nanosec,
header.frame_id, name, and position/velocity/effort as float64 numpy arrays), which
snake_msgs_bridge.joint_state.joint_state_to_arrays and node_inputs.positions_or_log read
like the message (so a bad message is rejected with the same reason as before); and a
node that publishes one writes its bytes with `JointStateEncoder` (a fixed layout for
fixed joint names, the stamp and values patched in).

Format: the ROS 2 CDR of the middleware (XCDR1 plain CDR, as in cdr_trajectory): a 4-byte
encapsulation header (0x00 0x01 little endian, 0x00 0x00 big endian), then the fields in
order, each primitive aligned to its size counted from the end of that header; a string is
a uint32 length (with its NUL) and the bytes, a sequence a uint32 count and its elements
(the doubles of a sequence aligned to 8 only when there are any). The bytes written are
exactly what rmw writes for the same Python message (checked in the tests against a
subscription's raw bytes, rclpy's serialize_message and rosbags).
Units: positions m (insertion) or rad, velocities per s, efforts N or N*m; stamps in ns.
"""
from __future__ import annotations

import struct
from typing import Sequence

from builtin_interfaces.msg import Time
import numpy as np

from .errors import MessageError

FIELDS = ('position', 'velocity', 'effort')
NS_PER_S = 1_000_000_000
_LITTLE = b'\x00\x01\x00\x00'


class Header:
    """std_msgs/Header: stamp (a builtin_interfaces Time message, as sent), frame_id."""

    __slots__ = ('stamp', 'frame_id')

    def __init__(self, stamp: Time, frame_id: str):
        self.stamp, self.frame_id = stamp, frame_id


class JointStateView:
    """A decoded JointState: header, name (list of str), position/velocity/effort (float64)."""

    __slots__ = ('header', 'name') + FIELDS


def decode_joint_state(raw: bytes) -> JointStateView:
    """
    Decode the JointState in `raw` (serialized CDR, as a raw subscription takes it).

    Raises MessageError 'bad_cdr' when the bytes do not hold a JointState (truncated,
    a length past the end, not plain CDR).
    """
    if len(raw) < 4 or raw[0] != 0 or raw[1] not in (0, 1):
        raise MessageError('bad_cdr', 'not a plain CDR message (encapsulation header)')
    endian = '<' if raw[1] == 1 else '>'
    mem = memoryview(raw)
    end = len(raw)
    u32 = struct.Struct(endian + 'I')
    pos = 4

    def count() -> int:
        nonlocal pos
        pos += -(pos - 4) % 4
        if pos + 4 > end:
            raise MessageError('bad_cdr', 'the message ends early')
        (n,) = u32.unpack_from(mem, pos)
        pos += 4
        if n > end - pos:
            raise MessageError('bad_cdr', f'a length of {n} runs past the end of the message')
        return n

    def string() -> str:
        nonlocal pos
        n = count()
        data = bytes(mem[pos:pos + n])
        pos += n
        return data[:-1].decode('utf-8', errors='replace') if n else ''

    if end < 12:
        raise MessageError('bad_cdr', 'the message ends early')
    sec, nanosec = struct.unpack_from(endian + 'iI', mem, 4)
    pos = 12
    view = JointStateView()
    view.header = Header(Time(sec=sec, nanosec=nanosec), string())
    view.name = [string() for _ in range(count())]
    f8 = np.dtype(endian + 'f8')
    for field in FIELDS:
        n = count()
        if n:
            pos += -(pos - 4) % 8
            if pos + 8 * n > end:
                raise MessageError('bad_cdr', f'JointState.{field} runs past the end')
            values = np.frombuffer(mem, f8, n, pos).astype(float)
            pos += 8 * n
        else:
            values = np.zeros(0)
        setattr(view, field, values)
    return view


def _string(text: str, pos: int) -> tuple[bytes, int]:
    """Return a CDR string's bytes written at `pos` (with its leading padding), and the end."""
    data = text.encode('utf-8') + b'\x00'
    pad = -pos % 4
    return bytes(pad) + struct.pack('<I', len(data)) + data, pos + pad + 4 + len(data)


def header_bytes(frame_id: str) -> tuple[bytes, int]:
    """
    Return a std_msgs/Header's bytes with a zero stamp (at offset 4 of the buffer), and its end.

    The end is counted from the end of the encapsulation header.
    """
    frame, pos = _string(frame_id, 8)
    return bytes(8) + frame, pos


def after_stamp(raw: bytes) -> bytes:
    """
    Return a serialized stamped message's bytes after its header stamp.

    Two messages with the same such bytes differ at most in header.stamp (the stamp is the
    first field, right after the 4-byte encapsulation header; 8 bytes).
    """
    return raw[12:]


def split_stamp(stamp_ns: int) -> tuple[int, int]:
    """Return (sec, nanosec) of a non-negative stamp in ns (ValueError if negative)."""
    stamp_ns = int(stamp_ns)
    if stamp_ns < 0:
        raise ValueError(f'a ROS time cannot be negative ({stamp_ns} ns)')
    return stamp_ns // NS_PER_S, stamp_ns % NS_PER_S


class JointStateEncoder:
    """
    Writes JointStates for fixed joint names, frame and filled fields as CDR bytes.

    `fields`: which of position/velocity/effort hold one value per name (the others are
    empty). The layout is computed once; `encode` copies it and patches in the stamp and
    the values (little endian).
    """

    def __init__(self, names: Sequence[str], fields: Sequence[str] = FIELDS,
                 frame_id: str = ''):
        unknown = set(fields) - set(FIELDS)
        if unknown:
            raise ValueError(f'unknown JointState fields {sorted(unknown)}')
        self.names, self.fields = list(names), tuple(f for f in FIELDS if f in fields)
        n = len(self.names)
        head, pos = header_bytes(frame_id)
        parts = [head]
        pad = -pos % 4
        parts.append(bytes(pad) + struct.pack('<I', n))
        pos += pad + 4
        for name in self.names:
            data, pos = _string(name, pos)
            parts.append(data)
        self._slices = {}
        for field in FIELDS:
            pad = -pos % 4
            filled = field in self.fields and n > 0
            parts.append(bytes(pad) + struct.pack('<I', n if field in self.fields else 0))
            pos += pad + 4
            if filled:
                pad = -pos % 8
                parts.append(bytes(pad + 8 * n))
                pos += pad
                self._slices[field] = slice(4 + pos, 4 + pos + 8 * n)
                pos += 8 * n
        self._template = _LITTLE + b''.join(parts)
        self._n = n

    def encode(self, stamp_ns: int, position=None, velocity=None, effort=None) -> bytes:
        """
        Return the CDR bytes of the JointState stamped `stamp_ns` (ns, >= 0).

        Each filled field needs one value per name (ValueError otherwise); a field given
        that the encoder leaves empty is a ValueError too.
        """
        buf = bytearray(self._template)
        struct.pack_into('<iI', buf, 4, *split_stamp(stamp_ns))
        for field, values in zip(FIELDS, (position, velocity, effort)):
            at = self._slices.get(field)
            if values is None:
                if field in self.fields:
                    raise ValueError(f'JointState.{field} is filled by this encoder: give it')
                continue
            if field not in self.fields:
                raise ValueError(f'JointState.{field} is empty in this encoder')
            values = np.asarray(values, dtype='<f8').reshape(-1)
            if values.size != self._n:
                raise ValueError(f'{field} has {values.size} values for {self._n} names')
            if at is not None:
                buf[at] = values.tobytes()
        return bytes(buf)


def encode_joint_state(names: Sequence[str], position=None, velocity=None, effort=None,
                       stamp_ns: int = 0, frame_id: str = '') -> bytes:
    """
    Return the CDR bytes of a JointState (little endian); a None field is empty.

    The bytes of joint_state.arrays_to_joint_state(...) with the same arguments.
    """
    given = dict(zip(FIELDS, (position, velocity, effort)))
    fields = [f for f, v in given.items() if v is not None]
    return JointStateEncoder(names, fields, frame_id).encode(stamp_ns, **{
        f: v for f, v in given.items() if v is not None})


class JointStateReader:
    """
    The positions of /joint_states in `joint_names` order, read from CDR bytes at once.

    `positions(raw)` takes the short way only for the states a follower nearly always gets:
    little endian, exactly `joint_names` in that order, positions and any velocities or
    efforts one per name and all finite (and, with check_stamp, a valid ROS time). It
    returns (stamp ns, positions (n,) m or rad) for them and None for every other message:
    the caller then decodes it (decode_joint_state) and checks it as any message
    (node_inputs.positions_or_log), which gives the reason a bad one is rejected for. So
    the short way accepts nothing the full check would refuse.
    """

    def __init__(self, joint_names: Sequence[str]):
        self.joint_names = list(joint_names)
        self._n = len(self.joint_names)
        parts, pos = [struct.pack('<I', self._n)], 4
        for name in self.joint_names:
            data, pos = _string(name, pos)
            parts.append(data)
        self._names = b''.join(parts)   # from a 4-aligned offset: the same bytes anywhere

    def read(self, raw: bytes, check_stamp: bool = False
             ) -> tuple[int, np.ndarray, np.ndarray | None] | None:
        """
        Return (stamp ns, positions, velocities) of a state the short way accepts, else None.

        Velocities (n,) m/s or rad/s, None when the state carries none (as
        joint_state.joint_state_to_arrays gives them).
        """
        if len(raw) < 16 or raw[0] != 0 or raw[1] != 1:
            return None
        sec, nanosec, frame = struct.unpack_from('<iII', raw, 4)
        if check_stamp and not (sec >= 0 and nanosec < NS_PER_S):
            return None
        pos = 16 + frame
        pos += -(pos - 4) % 4
        end = pos + len(self._names)
        if raw[pos:end] != self._names:
            return None
        n, q, qd = self._n, None, None
        pos = end
        for field in FIELDS:
            pos += -(pos - 4) % 4
            if pos + 4 > len(raw):
                return None
            (count,) = struct.unpack_from('<I', raw, pos)
            pos += 4
            if count == 0:
                if field == 'position' and n:
                    return None
                continue
            if count != n:
                return None
            pos += -(pos - 4) % 8
            if pos + 8 * n > len(raw):
                return None
            values = np.frombuffer(raw, '<f8', n, pos)
            if not np.isfinite(values).all():
                return None
            if field == 'position':
                q = values.astype(float)
            elif field == 'velocity':
                qd = values.astype(float)
            pos += 8 * n
        if q is None:
            return None
        return sec * NS_PER_S + nanosec, q, qd

    def positions(self, raw: bytes, check_stamp: bool = False) -> tuple[int, np.ndarray] | None:
        """Return (stamp ns, positions) of a state the short way accepts, else None."""
        got = self.read(raw, check_stamp)
        return None if got is None else got[:2]
