"""
geometry_msgs PointStamped and PoseArray written straight from numpy as CDR bytes (no rclpy).

For a node that publishes them for every /joint_states (description_node): the bytes are
those rmw writes for the Python message geometry.array_to_point_stamped /
matrices_to_pose_array build from the same values (checked in the tests), without building
it. Positions in metres, orientations as unit quaternions (x, y, z, w) by Shepperd's
method as geometry.matrix_to_quaternion (vectorised here: equal to it within 1e-15); the
frame is the header's frame_id, stamps in ns.
Format as cdr_joint_state (XCDR1 little endian).
"""
from __future__ import annotations

import struct

import numpy as np

from .cdr_joint_state import header_bytes, split_stamp

_LITTLE = b'\x00\x01\x00\x00'


def quaternions(R: np.ndarray) -> np.ndarray:
    """
    Return the unit quaternion (x, y, z, w) of every rotation matrix in R (n, 3, 3): (n, 4).

    Shepperd's method, branch for branch as geometry.matrix_to_quaternion: from the trace
    where it is positive, else from the largest diagonal element.
    """
    R = np.asarray(R, dtype=float)
    n = R.shape[0]
    q = np.empty((n, 4))
    t = R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2]
    pos = t > 0
    if pos.any():
        r = R[pos]
        s = 2.0 * np.sqrt(t[pos] + 1.0)
        q[pos, 0] = (r[:, 2, 1] - r[:, 1, 2]) / s
        q[pos, 1] = (r[:, 0, 2] - r[:, 2, 0]) / s
        q[pos, 2] = (r[:, 1, 0] - r[:, 0, 1]) / s
        q[pos, 3] = 0.25 * s
    for k in np.flatnonzero(~pos):
        r = R[k]
        i = int(np.argmax(np.diag(r)))
        j, m = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[m, m])
        q[k, 3] = (r[m, j] - r[j, m]) / s
        q[k, i] = 0.25 * s
        q[k, j] = (r[j, i] + r[i, j]) / s
        q[k, m] = (r[m, i] + r[i, m]) / s
    return q / np.sqrt(np.einsum('ij,ij->i', q, q))[:, None]


def restamp(encoded: bytes, stamp_ns: int) -> bytes:
    """
    Return the CDR message `encoded` with its header's stamp set to stamp_ns (ns).

    For any message these encoders (or cdr_joint_state's) write: the stamp is the first
    field, right after the 4-byte encapsulation header. Byte-identical to encoding the same
    values with the new stamp.
    """
    buf = bytearray(encoded)
    struct.pack_into('<iI', buf, 4, *split_stamp(stamp_ns))
    return bytes(buf)


class PointStampedEncoder:
    """Writes PointStamped messages in one frame: encode(stamp_ns, p (3,) m) -> bytes."""

    def __init__(self, frame_id: str):
        head, pos = header_bytes(frame_id)
        pad = -pos % 8
        self._at = 4 + pos + pad
        self._template = _LITTLE + head + bytes(pad + 24)

    def encode(self, stamp_ns: int, point) -> bytes:
        buf = bytearray(self._template)
        struct.pack_into('<iI', buf, 4, *split_stamp(stamp_ns))
        x, y, z = (float(v) for v in point)
        struct.pack_into('<3d', buf, self._at, x, y, z)
        return bytes(buf)


class PoseArrayEncoder:
    """
    Writes PoseArray messages in one frame with a fixed number of poses.

    encode(stamp_ns, transforms (n, 4, 4)) -> bytes: each pose's position is the
    transform's translation (m), its orientation the quaternion of the rotation
    (`quaternions`).
    """

    def __init__(self, frame_id: str, n_poses: int):
        head, pos = header_bytes(frame_id)
        pad = -pos % 4
        count = bytes(pad) + struct.pack('<I', n_poses)
        pos += pad + 4
        pad = -pos % 8 if n_poses else 0
        self._at, self._n = 4 + pos + pad, int(n_poses)
        self._template = _LITTLE + head + count + bytes(pad + 56 * n_poses)

    def encode(self, stamp_ns: int, transforms: np.ndarray) -> bytes:
        transforms = np.asarray(transforms, dtype=float)
        if transforms.shape != (self._n, 4, 4):
            raise ValueError(f'{transforms.shape} transforms; expected ({self._n}, 4, 4)')
        buf = bytearray(self._template)
        struct.pack_into('<iI', buf, 4, *split_stamp(stamp_ns))
        values = np.empty((self._n, 7), dtype='<f8')
        values[:, :3] = transforms[:, :3, 3]
        if self._n:
            values[:, 3:] = quaternions(transforms[:, :3, :3])
        buf[self._at:self._at + 56 * self._n] = values.tobytes()
        return bytes(buf)
