"""geometry_msgs points and poses <-> numpy (metres, base_link unless stated)."""
from __future__ import annotations

from geometry_msgs.msg import Point, PointStamped, Pose, PoseArray, Twist
import numpy as np

from .errors import MessageError
from .stamps import ns_to_time


def check_frame(frame_id: str, expected: str) -> None:
    """Raise MessageError('wrong_frame') unless frame_id is `expected` (no TF here)."""
    if frame_id != expected:
        raise MessageError('wrong_frame',
                           f'frame {frame_id!r} is not supported; send points in {expected!r}')


def point_to_array(point: Point) -> np.ndarray:
    """(3,) array of a Point; raises MessageError on NaN/inf."""
    p = np.array([point.x, point.y, point.z], dtype=float)
    if not np.all(np.isfinite(p)):
        raise MessageError('non_finite', f'point {p.tolist()} has NaN or infinite coordinates')
    return p


def twist_to_arrays(twist: Twist) -> tuple[np.ndarray, np.ndarray]:
    """(linear (3,) m/s, angular (3,) rad/s) of a Twist; raises MessageError on NaN/inf."""
    lin = np.array([twist.linear.x, twist.linear.y, twist.linear.z], dtype=float)
    ang = np.array([twist.angular.x, twist.angular.y, twist.angular.z], dtype=float)
    if not (np.all(np.isfinite(lin)) and np.all(np.isfinite(ang))):
        raise MessageError('non_finite', f'twist linear {lin.tolist()} angular {ang.tolist()} '
                                         'has NaN or infinite values')
    return lin, ang


def array_to_point_stamped(p, stamp_ns: int, frame_id: str) -> PointStamped:
    msg = PointStamped()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = frame_id
    msg.point.x, msg.point.y, msg.point.z = (float(v) for v in p)
    return msg


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Return the unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    t = np.trace(R)
    if t > 0:
        s = 2.0 * np.sqrt(t + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0, 0.0, 0.0, (R[k, j] - R[j, k]) / s]
        q[i] = 0.25 * s
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
    q = np.array(q)
    return q / np.linalg.norm(q)


def quaternion_to_matrix(q) -> np.ndarray:
    """Rotation matrix of a quaternion (x, y, z, w); raises MessageError if not normalisable."""
    x, y, z, w = (float(v) for v in q)
    n = np.sqrt(x * x + y * y + z * z + w * w)
    if not np.isfinite(n) or n < 1e-9:
        raise MessageError('bad_orientation', f'quaternion {[x, y, z, w]} cannot be normalised')
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_pose(T: np.ndarray) -> Pose:
    """Pose of a 4x4 homogeneous transform."""
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in T[:3, 3])
    qx, qy, qz, qw = matrix_to_quaternion(T[:3, :3])
    pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = qx, qy, qz, qw
    return pose


def pose_to_matrix(pose: Pose) -> np.ndarray:
    """4x4 homogeneous transform of a Pose; raises MessageError on NaN/inf or a zero quaternion."""
    T = np.eye(4)
    T[:3, 3] = point_to_array(pose.position)
    o = pose.orientation
    T[:3, :3] = quaternion_to_matrix((o.x, o.y, o.z, o.w))
    return T


def matrices_to_pose_array(Ts: np.ndarray, stamp_ns: int, frame_id: str) -> PoseArray:
    msg = PoseArray()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = frame_id
    msg.poses = [matrix_to_pose(T) for T in Ts]
    return msg
