"""
Hostile ROS messages for the reliability tests.

Hypothesis strategies and an in-process harness that counts what a node's subscriptions really
received.

Strategies cover NaN, +-inf, huge and denormal numbers, empty and duplicated joint names,
wrong lengths, wrong frames, empty arrays, unknown marker types and actions, negative
sizes, and stamps of zero, far future and non-canonical (negative seconds, nanoseconds
past one second). Each message strategy is a mix of valid and broken messages: the tests
decide with their own oracle which is which.

`NodeHarness` puts a node under test and a probe on one private Context and executor and
wraps every subscription callback of the node with a counter, so a test knows exactly how
many messages each callback ran on (a burst is only counted once the node processed it),
and an exception in a callback fails the test (it propagates out of spin).
"""
from __future__ import annotations

from collections import Counter
from functools import lru_cache
import math

from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, PointStamped, Pose, PoseArray, Twist, TwistStamped
from hypothesis import strategies as st
from sensor_msgs.msg import JointState
from snake_msgs_bridge.on_demand import is_on_demand
from snake_msgs_bridge.testing.probe import Probe
from std_msgs.msg import ColorRGBA
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

INT32_MAX = 2 ** 31 - 1
UINT32_MAX = 2 ** 32 - 1
NS_PER_S = 1_000_000_000

NASTY_FLOATS = (math.nan, -math.nan, math.inf, -math.inf, 1e308, -1e308, 1.7976931348623157e308,
                5e-324, -5e-324, 2.2250738585072014e-308, 1e-300, 0.0, -0.0, 1e20, -1e20)

# the marker types and actions a MarkerArray can carry (and some it cannot)
MARKER_TYPES = tuple(range(-2, 14)) + (100, 2 ** 31 - 1)
MARKER_ACTIONS = (-1, 0, 1, 2, 3, 4, 7)


@lru_cache(maxsize=None)  # strategies are built once: building them costs more than drawing
def nasty_floats(low: float = -1.0, high: float = 1.0):
    """Floats hostile to numeric code, mixed with ordinary values in [low, high]."""
    return st.one_of(st.sampled_from(NASTY_FLOATS), st.floats(low, high))


@lru_cache(maxsize=None)  # strategies are built once: building them costs more than drawing
def float_lists(low: float = -1.0, high: float = 1.0, n: int = 6):
    """Return lists of n floats (weighted to n) with some nasty entries, or of another length."""
    good = st.lists(st.floats(low, high), min_size=n, max_size=n)
    bad = st.lists(nasty_floats(low, high), min_size=0, max_size=2 * n + 1)
    return st.one_of(good, good, bad)


@lru_cache(maxsize=None)
def optional_float_lists(low: float = -1.0, high: float = 1.0, n: int = 6):
    """Return an empty list (a field left out) or float_lists."""
    return st.one_of(st.just([]), float_lists(low, high, n))


@lru_cache(maxsize=None)
def coordinates(low: float, high: float):
    """Return a coordinate: mostly in [low, high], sometimes nasty."""
    return st.one_of(st.floats(low, high), nasty_floats(low, high))


@lru_cache(maxsize=None)  # strategies are built once: building them costs more than drawing
def stamps():
    """(sec, nanosec) pairs: zero, far future, random canonical, and non-canonical ones."""
    canonical = st.tuples(st.integers(0, INT32_MAX), st.integers(0, NS_PER_S - 1))
    return st.one_of(
        st.just((0, 0)), st.just((INT32_MAX, NS_PER_S - 1)), canonical, canonical,
        st.tuples(st.integers(-2 ** 31, -1), st.integers(0, UINT32_MAX)),
        st.tuples(st.integers(0, INT32_MAX), st.integers(NS_PER_S, UINT32_MAX)))


def time_msg(stamp) -> Time:
    return Time(sec=stamp[0], nanosec=stamp[1])


def canonical(stamp: Time) -> bool:
    """Return a stamp a node can echo through integer nanoseconds (sec >= 0, nanosec < 1 s)."""
    return stamp.sec >= 0 and stamp.nanosec < NS_PER_S


@lru_cache(maxsize=None)  # strategies are built once: building them costs more than drawing
def frames(expected: str = 'base_link'):
    return st.one_of(st.just(expected), st.just(expected), st.just(''), st.just('world'),
                     st.just(expected + ' '), st.text(max_size=12))


@lru_cache(maxsize=None)  # strategies are built once: building them costs more than drawing
def joint_names(names):
    """Return the robot's names in any order or broken: empty, duplicated, unknown, short, long."""
    names = list(names)
    good = st.permutations(names)
    broken = st.one_of(
        st.just([]),
        st.permutations(names).map(lambda p: p[:-1] + [p[0]]),           # a duplicate
        st.permutations(names).map(lambda p: p[:-1]),                     # one missing
        st.permutations(names).map(lambda p: p + ['extra']),              # one unknown
        st.permutations(names).map(lambda p: p[:-1] + ['']),              # an empty name
        st.lists(st.text(max_size=8), max_size=8))
    return st.one_of(good, good, broken)


@st.composite
def joint_states(draw, names, low=-1.0, high=1.0):
    n = len(names)
    msg = JointState()
    msg.header.stamp = time_msg(draw(stamps()))
    msg.header.frame_id = draw(frames())
    msg.name = draw(joint_names(tuple(names)))
    msg.position = draw(float_lists(low, high, n))
    msg.velocity = draw(optional_float_lists(low, high, n))
    msg.effort = draw(optional_float_lists(low, high, n))
    return msg


@st.composite
def point_stampeds(draw, low=-0.4, high=0.4):
    msg = PointStamped()
    msg.header.stamp = time_msg(draw(stamps()))
    msg.header.frame_id = draw(frames())
    msg.point.x, msg.point.y, msg.point.z = (draw(coordinates(low, high)) for _ in range(3))
    return msg


@lru_cache(maxsize=None)  # strategies are built once: building them costs more than drawing
def durations():
    return st.one_of(st.tuples(st.integers(0, 20), st.integers(0, NS_PER_S - 1)),
                     st.tuples(st.integers(-2 ** 31, INT32_MAX), st.integers(0, UINT32_MAX)))


@st.composite
def joint_trajectories(draw, names, low=-1.0, high=1.0, max_points=6):
    n = len(names)
    msg = JointTrajectory()
    msg.header.stamp = time_msg(draw(stamps()))
    msg.header.frame_id = draw(frames())
    msg.joint_names = draw(joint_names(tuple(names)))
    count = draw(st.integers(0, max_points))
    increasing = draw(st.booleans())
    points = []
    for k in range(count):
        p = JointTrajectoryPoint()
        for field in ('positions', 'velocities', 'accelerations', 'effort'):
            setattr(p, field, draw(optional_float_lists(low, high, n) if field == 'effort'
                                   else float_lists(low, high, n)))
        if increasing:
            p.time_from_start = Duration(sec=k, nanosec=draw(st.integers(0, NS_PER_S - 1)))
        else:
            sec, nsec = draw(durations())
            p.time_from_start = Duration(sec=sec, nanosec=nsec)
        points.append(p)
    msg.points = points
    return msg


@st.composite
def markers(draw, expected_frame='base_link'):
    m = Marker()
    m.header.stamp = time_msg(draw(stamps()))
    m.header.frame_id = draw(frames(expected_frame))
    m.ns = draw(_MARKER_NS)
    m.id = draw(_MARKER_ID)
    m.type = draw(_MARKER_TYPE)
    m.action = draw(_MARKER_ACTION)
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (draw(coordinates(-0.3, 0.3))
                                                               for _ in range(3))
    m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = (
        *(draw(_QUAT_XYZ) for _ in range(3)), draw(_QUAT_W))
    m.scale.x, m.scale.y, m.scale.z = (draw(coordinates(-0.05, 0.05)) for _ in range(3))
    m.points = [Point(x=draw(nasty_floats()), y=draw(nasty_floats()), z=draw(nasty_floats()))
                for _ in range(draw(_MESH_POINTS))]
    m.color = ColorRGBA(r=draw(nasty_floats()), g=0.5, b=0.5, a=1.0)
    m.text = draw(_TEXT)
    return m


def marker_arrays(expected_frame='base_link', max_markers=4):
    return st.lists(
        markers(expected_frame), max_size=max_markers).map(lambda ms: MarkerArray(markers=ms))


@st.composite
def pose_arrays(draw, low=-0.4, high=0.4, max_poses=5):
    msg = PoseArray()
    msg.header.stamp = time_msg(draw(stamps()))
    msg.header.frame_id = draw(frames())
    poses = []
    for _ in range(draw(st.integers(0, max_poses))):
        p = Pose()
        p.position.x, p.position.y, p.position.z = (draw(coordinates(low, high)) for _ in range(3))
        p.orientation.w = draw(_QUAT_W)
        poses.append(p)
    msg.poses = poses
    return msg


@st.composite
def twists(draw, scale=0.05):
    t = Twist()
    for part in (t.linear, t.angular):
        part.x, part.y, part.z = (draw(coordinates(-scale, scale)) for _ in range(3))
    return t


@st.composite
def twist_stampeds(draw, scale=0.05):
    msg = TwistStamped()
    msg.header.stamp = time_msg(draw(stamps()))
    msg.header.frame_id = draw(frames())
    msg.twist = draw(twists(scale))
    return msg


_MARKER_NS = st.one_of(st.just('fuzz'), st.text(max_size=6))
_MARKER_ID = st.integers(-2 ** 31, INT32_MAX)
_MARKER_TYPE = st.one_of(st.sampled_from((Marker.SPHERE, Marker.CUBE, Marker.CYLINDER,
                                          Marker.TRIANGLE_LIST)),
                         st.sampled_from(MARKER_TYPES))
_MARKER_ACTION = st.one_of(st.just(Marker.ADD), st.sampled_from(MARKER_ACTIONS))
_QUAT_XYZ = st.one_of(st.just(0.0), nasty_floats())
_QUAT_W = st.one_of(st.just(1.0), st.just(0.0), nasty_floats())
_MESH_POINTS = st.sampled_from((0, 3, 11, 12, 13))
_TEXT = st.text(max_size=10)


class NodeHarness:
    """
    A node under test plus a probe on one private Context and executor.

    `factory(context=...)` builds the node. Every subscription callback of the node is
    wrapped so that `received[topic]` counts the messages it ran on (keyed by the name
    relative to the node's namespace, i.e. the registry's `Topic.name`).
    """

    def __init__(self, factory, name: str = 'fuzz_probe', **node_kwargs):
        self.probe = Probe(name)
        self.node = factory(context=self.probe.context, **node_kwargs)
        self.probe.add_node(self.node)
        self.received: Counter = Counter()
        self.on_demand: set = set()   # topics the node reads on demand (no callback runs)
        for sub in self.node.subscriptions:
            prefix = self.node.get_namespace().rstrip('/') + '/'
            name = sub.topic_name.removeprefix(prefix)
            if is_on_demand(sub):
                self.on_demand.add(name)
            else:
                sub.callback = self._counting(name, sub.callback)

    def _counting(self, topic: str, callback):
        def counted(msg):
            self.received[topic] += 1
            return callback(msg)
        return counted

    def send_all(self, topic, messages, timeout: float = 30.0) -> bool:
        """
        Publish `messages` on `topic` and spin until the node's callback ran on all of them.

        A topic the node reads on demand is only published (counted as sent). Bursts longer than
        the topic's history depth are sent in slices of that depth (a keep-last reader may drop
        what it has not taken yet; that is QoS, not a node fault).
        """
        if topic.name in self.on_demand:
            # read on demand (snake_msgs_bridge.on_demand): the node takes the newest when it
            # needs it, so each message is only delivered here; the test's next query reads it
            for msg in messages:
                self.probe.publish(topic, msg)
                self.probe.spin_for(0.001)
            self.received[topic.name] += len(messages)
            return True
        depth = max(1, int(topic.qos.depth))
        for start in range(0, len(messages), depth):
            chunk = messages[start:start + depth]
            target = self.received[topic.name] + len(chunk)
            for msg in chunk:
                self.probe.publish(topic, msg)
            if not self.probe.spin_until(lambda: self.received[topic.name] >= target, timeout):
                return False
        return True

    def close(self) -> None:
        self.node.destroy_node()
        self.probe.close()
