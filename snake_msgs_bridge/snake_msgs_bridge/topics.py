"""Every topic name and QoS profile of the stack, in one place (see README, 'Topics').

Nodes, tests, the demo and the recorder take names and profiles from here; no topic
string or QoS literal appears anywhere else.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)

BASE_FRAME = 'base_link'
WORLD_FRAME = 'world'


def reliable(depth: int = 10) -> QoSProfile:
    """Reliable, volatile, keep-last `depth`."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def latched(depth: int = 1) -> QoSProfile:
    """Reliable + transient_local: a late subscriber still receives the last `depth` messages."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def message_class(type_name: str):
    """Message class of a 'pkg/msg/Type' name (the form MCAP schemas and `ros2 topic` use)."""
    pkg, kind, cls = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), cls)


@dataclass(frozen=True)
class Topic:
    """A topic: name, message type as 'pkg/msg/Type', QoS and who talks on it."""

    name: str
    type_name: str
    qos: QoSProfile
    publisher: str
    subscriber: str

    @property
    def msg_class(self):
        """The Python message class of this topic."""
        return message_class(self.type_name)


ROBOT_DESCRIPTION = Topic('/robot_description', 'std_msgs/msg/String', latched(), 'description_node', 'all')
JOINT_STATES = Topic('/joint_states', 'sensor_msgs/msg/JointState', reliable(10), 'robot_node', 'all')
TIP = Topic('/snake/tip', 'geometry_msgs/msg/PointStamped', reliable(10), 'description_node', 'all')
LINK_POSES = Topic('/snake/link_poses', 'geometry_msgs/msg/PoseArray', reliable(10), 'description_node', 'all')

ALL_TOPICS: tuple[Topic, ...] = (ROBOT_DESCRIPTION, JOINT_STATES, TIP, LINK_POSES)
