"""
Every topic name and QoS profile of the stack, in one place (see README, 'Topics').

Nodes, tests, the demo and the recorder take names and profiles from here; no topic
string or QoS literal appears anywhere else.

Names are relative (`joint_states`, `snake/ik/request`): each node resolves them in its
own namespace, so `--ros-args -r __ns:=/left` or a launch `namespace` moves a whole stack
(`/left/joint_states`, ...), as robot_state_publisher users expect of `robot_description`
and `joint_states`. In the root namespace they resolve to `/joint_states` etc., the names
a recording holds (`Topic.resolved`).
"""
from __future__ import annotations

from dataclasses import dataclass
import importlib

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

BASE_FRAME = 'base_link'
WORLD_FRAME = 'world'


def reliable(depth: int = 10) -> QoSProfile:
    """Reliable, volatile, keep-last `depth`."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def latched(depth: int = 1) -> QoSProfile:
    """Reliable + transient_local: a late subscriber still receives the last `depth` messages."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def deeper(qos: QoSProfile, depth: int) -> QoSProfile:
    """
    Return a copy of a topic's QoS with at least `depth` history.

    Return a copy of a topic's QoS with at least `depth` history (depth is local to an endpoint, so
    the copy stays compatible with every peer of the topic's profile).
    """
    return QoSProfile(depth=max(
        int(qos.depth), depth), history=qos.history, reliability=qos.reliability,
                      durability=qos.durability)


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
        """Return the Python message class of this topic."""
        return message_class(self.type_name)

    def resolved(self, namespace: str = '/') -> str:
        """
        Return the absolute name in `namespace`.

        ('/': `/joint_states`; '/left': `/left/joint_states`), as `ros2 topic list` shows it and
        a recording stores it.
        """
        return resolve(self.name, namespace)


def resolve(name: str, namespace: str = '/') -> str:
    """Return a topic name made absolute in `namespace` (absolute names stay as they are)."""
    if name.startswith('/'):
        return name
    return f"{namespace.rstrip('/')}/{name}"


def topic_of(name: str) -> 'Topic | None':
    """
    Return the stack's topic whose relative name ends `name`, None for another name.

    The (resolved) `name` ends with the topic's relative name, e.g. `/left/joint_states` ->
    JOINT_STATES. cmd_vel: the Twist variant.
    """
    for t in ALL_TOPICS:
        if name == t.name or name.endswith('/' + t.name):
            return t
    return None


# sensor-data style best effort is avoided on purpose: every consumer of these topics
# (recorder, replay tests, safety checks) needs every message. Requests and their statuses
# keep 100: a client that falls behind while a burst of answers arrives (superseded plans)
# lost statuses from a reader history of 10 (seen: 27-127 of 200 plan statuses).
ROBOT_DESCRIPTION = Topic('robot_description', 'std_msgs/msg/String', latched(),
                          'description_node', 'all')
# joint_states runs at up to 500 Hz: depth 100 (0.2 s) lets a briefly descheduled reader catch up
# instead of losing states from the writer's history.
JOINT_STATES = Topic('joint_states', 'sensor_msgs/msg/JointState', reliable(100), 'robot_node',
                     'all')
TIP = Topic('snake/tip', 'geometry_msgs/msg/PointStamped', reliable(10), 'description_node', 'all')
LINK_POSES = Topic('snake/link_poses', 'geometry_msgs/msg/PoseArray', reliable(10),
                   'description_node', 'all')

JOINT_COMMAND = Topic('snake/joint_command', 'sensor_msgs/msg/JointState', reliable(10),
                      'planner_node, teleop_node', 'robot_node, planner_node (other commanders)')
ROBOT_STATUS = Topic('snake/robot/status', 'diagnostic_msgs/msg/DiagnosticArray', reliable(10),
                     'robot_node', 'operator')

IK_REQUEST = Topic('snake/ik/request', 'geometry_msgs/msg/PointStamped', reliable(100), 'client',
                   'ik_node')
IK_SOLUTION = Topic('snake/ik/solution', 'sensor_msgs/msg/JointState', reliable(100), 'ik_node',
                    'client')
IK_STATUS = Topic('snake/ik/status', 'diagnostic_msgs/msg/DiagnosticArray', reliable(100),
                  'ik_node', 'client')

DYNAMICS_REQUEST = Topic('snake/dynamics/request', 'trajectory_msgs/msg/JointTrajectory',
                         reliable(100), 'client', 'torque_node')
DYNAMICS_TORQUES = Topic('snake/dynamics/torques', 'trajectory_msgs/msg/JointTrajectory',
                         reliable(100), 'torque_node', 'client')
DYNAMICS_STATUS = Topic('snake/dynamics/status', 'diagnostic_msgs/msg/DiagnosticArray',
                        reliable(100), 'torque_node', 'client')

OBSTACLES = Topic('snake/obstacles', 'visualization_msgs/msg/MarkerArray', latched(),
                  'obstacle_node', 'planner_node, teleop_node, displays')
OBSTACLES_UPDATE = Topic('snake/obstacles/update', 'visualization_msgs/msg/MarkerArray',
                         reliable(10), 'client', 'obstacle_node')
OBSTACLES_STATUS = Topic('snake/obstacles/status', 'diagnostic_msgs/msg/DiagnosticArray',
                         reliable(100), 'obstacle_node', 'client')

PLAN_REQUEST = Topic('snake/plan/request', 'geometry_msgs/msg/PoseArray', reliable(100), 'client',
                     'planner_node')
PLAN_TRAJECTORY = Topic('snake/plan/trajectory', 'trajectory_msgs/msg/JointTrajectory', latched(),
                        'planner_node', 'all')
PLAN_STATUS = Topic('snake/plan/status', 'diagnostic_msgs/msg/DiagnosticArray', reliable(100),
                    'planner_node', 'client')

TELEOP_CMD_VEL = Topic('snake/teleop/cmd_vel', 'geometry_msgs/msg/Twist', reliable(10), 'operator',
                       'teleop_node')
TELEOP_CMD_VEL_STAMPED = Topic('snake/teleop/cmd_vel', 'geometry_msgs/msg/TwistStamped',
                               reliable(10), 'operator', 'teleop_node')
TELEOP_TARGET = Topic('snake/teleop/target', 'geometry_msgs/msg/PointStamped', reliable(10),
                      'operator', 'teleop_node')
# master device (a surgeon's handle): its position, and the clutch (True = engaged)
TELEOP_MASTER = Topic('snake/teleop/master', 'geometry_msgs/msg/PoseStamped', reliable(100),
                      'master device', 'teleop_node')
TELEOP_CLUTCH = Topic('snake/teleop/clutch', 'std_msgs/msg/Bool', reliable(10), 'master device',
                      'teleop_node')
TELEOP_STATUS = Topic('snake/teleop/status', 'diagnostic_msgs/msg/DiagnosticArray', reliable(10),
                      'teleop_node', 'operator')

RECORDER_STATUS = Topic('snake/recorder/status', 'diagnostic_msgs/msg/DiagnosticArray', latched(),
                        'recorder', 'client')
VIEWER_STATUS = Topic('snake/viewer/status', 'diagnostic_msgs/msg/DiagnosticArray', reliable(10),
                      'viewer', 'operator')

# Every topic of the stack once (the stamped cmd_vel variant shares its name with Twist).
ALL_TOPICS: tuple[Topic, ...] = (
    ROBOT_DESCRIPTION, JOINT_STATES, TIP, LINK_POSES, JOINT_COMMAND, ROBOT_STATUS,
    IK_REQUEST, IK_SOLUTION, IK_STATUS,
    DYNAMICS_REQUEST, DYNAMICS_TORQUES, DYNAMICS_STATUS,
    OBSTACLES, OBSTACLES_UPDATE, OBSTACLES_STATUS,
    PLAN_REQUEST, PLAN_TRAJECTORY, PLAN_STATUS,
    TELEOP_CMD_VEL, TELEOP_TARGET, TELEOP_MASTER, TELEOP_CLUTCH, TELEOP_STATUS, RECORDER_STATUS,
    VIEWER_STATUS,
)


def describe_qos(qos: QoSProfile) -> str:
    """'reliable, transient_local, depth 1' style summary of a profile."""
    return f'{qos.reliability.name.lower()}, {qos.durability.name.lower()}, depth {qos.depth}'


def markdown_table() -> str:
    """
    Return the README's topic table, generated from this registry.

    Return the README's topic table, generated from this registry (`python -m
    snake_msgs_bridge.topics`).
    """
    rows = ['| topic | type | QoS | publisher → subscriber |', '|---|---|---|---|']
    for t in ALL_TOPICS + (TELEOP_CMD_VEL_STAMPED,):
        rows.append(f'| `{t.name}` | {t.type_name} | {describe_qos(t.qos)} | {t.publisher} → '
                    f'{t.subscriber} |')
    return '\n'.join(rows)


if __name__ == '__main__':
    print(markdown_table())
