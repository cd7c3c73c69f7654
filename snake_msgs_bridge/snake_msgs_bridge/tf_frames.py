"""
/tf and /tf_static from /robot_description and /joint_states, without rclpy.

What robot_state_publisher publishes, computed in process (for recordings and displays).

Each URDF joint gives one transform, header.frame_id = its parent link, child_frame_id = its
child link, translation in m and rotation as a unit quaternion (x, y, z, w), the child's
pose in the parent's frame. Fixed joints go to /tf_static (once per description, latched),
moving joints to /tf for each joint state, stamped with the joint state's header.stamp and
holding the joints the state names (as robot_state_publisher does).

Messages are tf2_msgs/msg/TFMessage, the standard definition, serialised as CDR by the
rosbags Jazzy typestore (this machine has no tf2_msgs Python package; rosbags' typestore
carries the type). `TfDeriver` is the recorder's hook: fed the raw CDR of the two input
topics, it returns the raw CDR of the derived messages.
"""
from __future__ import annotations

from collections import deque
import math
from typing import Sequence

import numpy as np
from rosbags.typesys import get_typestore, Stores

from .geometry import matrix_to_quaternion, quaternion_to_matrix
from .urdf_kinematics import parse_urdf, UrdfError, UrdfRobot

TF_TOPIC, TF_STATIC_TOPIC = '/tf', '/tf_static'    # the tf2 convention: absolute names
TF_TYPE = 'tf2_msgs/msg/TFMessage'
TF_QOS = {'history': 'keep_last', 'depth': 100, 'reliability': 'reliable',
          'durability': 'volatile'}
TF_STATIC_QOS = {'history': 'keep_last', 'depth': 1, 'reliability': 'reliable',
                 'durability': 'transient_local'}
STRING_TYPE, JOINT_STATE_TYPE = 'std_msgs/msg/String', 'sensor_msgs/msg/JointState'

_STORE = get_typestore(Stores.ROS2_JAZZY)
_TFMessage = _STORE.types[TF_TYPE]
_TransformStamped = _STORE.types['geometry_msgs/msg/TransformStamped']
_Header = _STORE.types['std_msgs/msg/Header']
_Time = _STORE.types['builtin_interfaces/msg/Time']
_Transform = _STORE.types['geometry_msgs/msg/Transform']
_Vector3 = _STORE.types['geometry_msgs/msg/Vector3']
_Quaternion = _STORE.types['geometry_msgs/msg/Quaternion']


def decode(data: bytes, type_name: str):
    """
    Return a CDR message as a rosbags object. rosbags insists the buffer ends with the message.

    CDR writers may pad a message's end to 4 or 8 bytes (rclpy's serialize_message does), so up to
    7 trailing bytes are tried away before giving up (the first error is raised).
    """
    try:
        return _STORE.deserialize_cdr(data, type_name)
    except Exception as first:  # noqa: BLE001 - rosbags raises SerdeError or struct errors
        for cut in range(1, 8):
            try:
                return _STORE.deserialize_cdr(data[:-cut], type_name)
            except Exception:  # noqa: BLE001
                continue
        raise first


def tf_definition() -> str:
    """Return the ros2msg schema text of tf2_msgs/msg/TFMessage (with its dependencies)."""
    return _STORE.generate_msgdef(TF_TYPE, ros_version=2)[0]


def _transform_stamped(T: np.ndarray, parent: str, child: str, stamp_ns: int):
    qx, qy, qz, qw = matrix_to_quaternion(T[:3, :3])
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return _TransformStamped(
        header=_Header(stamp=_Time(sec=sec, nanosec=nsec), frame_id=parent), child_frame_id=child,
        transform=_Transform(
            translation=_Vector3(x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
            rotation=_Quaternion(x=float(qx), y=float(qy), z=float(qz), w=float(qw))))


def static_tf(robot: UrdfRobot, stamp_ns: int) -> bytes:
    """CDR of the /tf_static TFMessage: every fixed joint's transform."""
    transforms = [_transform_stamped(j.origin, j.parent, j.child, stamp_ns)
                  for j in robot.joints if j.type == 'fixed']
    return bytes(_STORE.serialize_cdr(_TFMessage(transforms=transforms), TF_TYPE))


def dynamic_tf(robot: UrdfRobot, names: Sequence[str], positions: Sequence[float],
               stamp_ns: int) -> bytes:
    """
    CDR of the /tf TFMessage of one joint state.

    The transform of every moving joint it names, at its position (rad or m); names that are no
    joint of the robot are skipped.
    """
    by_name = {j.name: j for j in robot.moving_joints}
    transforms = [_transform_stamped(by_name[n].transform(float(q)), by_name[n].parent,
                                     by_name[n].child,
                                     stamp_ns)
                  for n, q in zip(names, positions) if n in by_name]
    return bytes(_STORE.serialize_cdr(_TFMessage(transforms=transforms), TF_TYPE))


def decode_tf(data: bytes) -> list[tuple[str, str, int, np.ndarray]]:
    """(parent, child, stamp_ns, 4x4) of each transform of a TFMessage's CDR."""
    out = []
    for t in _STORE.deserialize_cdr(data, TF_TYPE).transforms:
        T = np.eye(4)
        r, p = t.transform.rotation, t.transform.translation
        T[:3, :3] = quaternion_to_matrix((r.x, r.y, r.z, r.w))
        T[:3, 3] = (p.x, p.y, p.z)
        out.append((t.header.frame_id, t.child_frame_id,
                    t.header.stamp.sec * 1_000_000_000 + t.header.stamp.nanosec, T))
    return out


class TfDeriver:
    """
    The recorder's hook.

    Raw CDR of /robot_description and /joint_states in, raw CDR of /tf_static and /tf out.

    `feed(topic, data)` returns [(derived topic, CDR bytes)]. Joint states that arrive
    before the first description are kept (up to `backlog` of them) and answered when it
    comes, so none is dropped silently. A description that is no usable URDF, or a joint
    state with a non-finite position or unknown names, counts in `errors` (reason -> count)
    and `last_error`; unknown names are skipped, a non-finite state gives no /tf.
    """

    def __init__(self, description_topic: str, joint_states_topic: str, backlog: int = 10000):
        self.description_topic = description_topic
        self.joint_states_topic = joint_states_topic
        self.robot: UrdfRobot | None = None
        self.errors: dict[str, int] = {}
        self.last_error = ''
        self._waiting: deque = deque(maxlen=backlog)

    def topics(self) -> list[tuple[str, str, dict, str, dict, str]]:
        """Return (name, type, QoS, schema, metadata, 'RIHS01_...' hash) of the derived topics."""
        meta = {'derived': 'true',
                'derived_from': f'{self.description_topic} {self.joint_states_topic}',
                'derived_by': 'snake_msgs_bridge.tf_frames (URDF forward kinematics, '
                              'as robot_state_publisher)'}
        rihs = _STORE.hash_rihs01(TF_TYPE)
        return [(TF_STATIC_TOPIC, TF_TYPE, TF_STATIC_QOS, tf_definition(), meta, rihs),
                (TF_TOPIC, TF_TYPE, TF_QOS, tf_definition(), meta, rihs)]

    def _error(self, reason: str, text: str) -> None:
        self.errors[reason] = self.errors.get(reason, 0) + 1
        self.last_error = text

    def feed(self, topic: str, data: bytes) -> list[tuple[str, bytes]]:
        """Return the derived messages (topic, CDR) of one raw message of an input topic."""
        if topic == self.description_topic:
            return self._description(data)
        if topic == self.joint_states_topic:
            if self.robot is None:
                if len(self._waiting) == self._waiting.maxlen:
                    self._error('no_description',
                                'joint states beyond the backlog before any description')
                self._waiting.append(data)
                return []
            return self._joint_state(data)
        return []

    def _description(self, data: bytes) -> list[tuple[str, bytes]]:
        try:
            text = decode(data, STRING_TYPE).data
            self.robot = parse_urdf(text)
        except UrdfError as e:
            self._error(e.reason, f'robot description: {e}')
            return []
        except Exception as e:  # noqa: BLE001 - undecodable CDR: counted, the recording goes on
            self._error('bad_message', f'robot description: {e}')
            return []
        stamp = 0
        if self._waiting:
            stamp = self._stamp_of(self._waiting[0])
        out = [(TF_STATIC_TOPIC, static_tf(self.robot, stamp))]
        while self._waiting:
            out += self._joint_state(self._waiting.popleft())
        return out

    @staticmethod
    def _stamp_of(data: bytes) -> int:
        try:
            s = decode(data, JOINT_STATE_TYPE).header.stamp
            return s.sec * 1_000_000_000 + s.nanosec
        except Exception:  # noqa: BLE001
            return 0

    def _joint_state(self, data: bytes) -> list[tuple[str, bytes]]:
        try:
            msg = decode(data, JOINT_STATE_TYPE)
        except Exception as e:  # noqa: BLE001
            self._error('bad_message', f'joint state: {e}')
            return []
        names, position = list(msg.name), list(msg.position)
        if len(names) != len(position):
            self._error('length_mismatch',
                        f'joint state with {len(names)} names and {len(position)} positions')
            return []
        if not all(math.isfinite(p) for p in position):
            self._error('non_finite', f'joint state with a non-finite position {position}')
            return []
        unknown = self.robot.unknown_joints(names)
        if unknown:
            self._error('unknown_joint', f'joint state names {unknown}, no joints of the URDF')
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        return [(TF_TOPIC, dynamic_tf(self.robot, names, position, stamp))]
