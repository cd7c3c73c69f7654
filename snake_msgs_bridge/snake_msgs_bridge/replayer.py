"""
replayer: publishes a bag's messages onto their topics, as recorded (raw bytes).

    replayer BAG [--rate R] [--loop] [--topics T ...] [--wait-for-subscribers S]
             [--clock [HZ]] [--ros-args -r /from:=/to ...]

BAG is a .mcap or .db3 file, a rosbag2 bag folder (or its metadata.yaml; mcap or sqlite3
storage, split files, metadata versions 4-9, zstd file or message compression) or a ROS 1
.bag file whose types exist in ROS 2 under the same names (converted to CDR by rosbags);
see `bags.py`. Messages keep their original spacing (log times)
scaled by 1/R (R = 1: original timing, 2: twice as fast); R = 0 publishes as fast as the
subscribers take them (reliable keep-all publishers: DDS flow control paces the replay).
Transient_local topics are republished as transient_local. With R = 0 a subscriber whose
queue is shallower than the burst can still drop messages (DDS keep-last readers); replay
tests therefore feed queries one at a time (see `replay.py`). --topics replays only those
(recorded names); ROS remapping (`--ros-args -r /snake/tip:=/old/tip`) moves a topic.
With --wait-for-subscribers S it first waits up to S seconds until every topic has a
subscriber. With --clock [HZ] (default 40 Hz), as `ros2 bag play --clock`, it publishes
/clock (rosgraph_msgs/Clock) with the recording's time at the playback position (the
recorded log time, advancing at R times the steady clock between messages), so nodes
started with use_sim_time:=true live in recorded time. It exits 0 when the recording has
been played (never with --loop), after the reliable subscribers acknowledged the last
messages; a bag it cannot play exits 2 with the reason (no traceback).
"""
from __future__ import annotations

import argparse
import sys

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
import rclpy.logging
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock as ClockMsg

from . import topics
from .bags import read_bag
from .parameters import NodeParameters
from .recording import RecordedTopic, ReplaySchedule
from .spin import init_stoppable, StartupError, StopRequest

_RELIABILITY = {'reliable': ReliabilityPolicy.RELIABLE,
                'best_effort': ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {'volatile': DurabilityPolicy.VOLATILE,
               'transient_local': DurabilityPolicy.TRANSIENT_LOCAL}


CLOCK_TOPIC = '/clock'
# rclpy's and rclcpp's time sources subscribe best effort, keep last 1 (rclcpp::ClockQoS)
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)


def replay_qos(topic: RecordedTopic, fast: bool) -> QoSProfile:
    """
    Publish QoS for a recorded topic.

    The stack's profile for its own topics, else the recorded offered profile (reliable by
    default); keep-all for volatile topics when `fast`.
    """
    known = topics.topic_of(topic.name)   # recorded names are absolute: /left/joint_states
    if known is not None:
        qos = known.qos
        reliability, durability, depth = qos.reliability, qos.durability, qos.depth
    else:
        rec = topic.qos or {}
        reliability = _RELIABILITY.get(rec.get('reliability'), ReliabilityPolicy.RELIABLE)
        durability = _DURABILITY.get(rec.get('durability'), DurabilityPolicy.VOLATILE)
        depth = max(int(rec.get('depth') or 10), 1)
    if fast and durability == DurabilityPolicy.VOLATILE:
        return QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=depth, reliability=reliability,
                          durability=durability)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=durability)


def _importable(type_name: str) -> bool:
    """Whether this install has the Python message class of 'pkg/msg/Type'."""
    try:
        topics.message_class(type_name)
        return True
    except (ImportError, AttributeError, ValueError):
        return False


class RecordedClock:
    """
    The recording's time (ns) at a playback position.

    The log time of the last message played, advanced by `rate` x the playback time since, never
    past the next message's log time (a message is never played before its recorded time shows on
    the clock) and never backwards within a pass (a new loop pass starts again at its first
    message).
    """

    def __init__(self, first_log_ns: int, rate: float):
        self.rate = rate
        self._log_ns, self._at_ns = first_log_ns, 0

    @property
    def last_ns(self) -> int:
        """Log time of the last message played (the first one's before any)."""
        return self._log_ns

    def played(self, log_ns: int, now_ns: int) -> None:
        """Note that a message recorded at `log_ns` was published at playback time `now_ns`."""
        self._log_ns, self._at_ns = log_ns, now_ns

    def time_ns(self, now_ns: int, next_log_ns: int | None) -> int:
        t = self._log_ns + int((now_ns - self._at_ns) * self.rate)
        if next_log_ns is not None and next_log_ns >= self._log_ns:
            t = min(t, next_log_ns)
        return t


class ReplayerNode(Node):
    """Publishers for a bag's topics and a schedule; `play(executor)` runs it."""

    def __init__(self, **kwargs):
        super().__init__('replayer', **kwargs)
        self.stop = StopRequest()   # main() gives it the process's (signals set it)
        params = NodeParameters(self)
        params.declare('file', '', 'Bag to play: a .mcap/.db3 file, a rosbag2 bag folder (or its '
                                   'metadata.yaml) or a ROS 1 .bag file')
        params.declare('rate', 1.0, 'Playback rate factor (1: original timing; 0: as fast as '
                                    'subscribers take them)', lo=0.0, hi=1000.0)
        params.declare('loop', False, 'Repeat the recording forever')
        params.declare('topics', Parameter.Type.STRING_ARRAY,
                       'Recorded topic names to replay (empty: all)')
        params.declare('wait_for_subscribers', 0.0, 'Wait up to this long (s) before playing '
                       'until every topic has a subscriber', lo=0.0, hi=600.0)
        params.declare('clock', 0.0, 'Publish /clock (rosgraph_msgs/Clock) with the recorded time '
                                     'at this rate (Hz; 0: no /clock), as ros2 bag play --clock',
                       lo=0.0, hi=10000.0)
        path = self.get_parameter('file').value
        if not path:
            raise ValueError('parameter file is empty: give the recording to play')
        rate = self.get_parameter('rate').value
        wanted = set(self.get_parameter_or(
            'topics', Parameter('topics', Parameter.Type.STRING_ARRAY, [])).value)
        recorded = read_bag(path, set()).topics
        unknown = wanted - set(recorded)
        if unknown:
            raise ValueError(f'topics {sorted(unknown)} are not in {path} (it has '
                             f'{sorted(recorded)})')
        chosen = {n: t for n, t in recorded.items() if not wanted or n in wanted}
        # a type this install has no Python package for (e.g. the recorder's derived /tf,
        # tf2_msgs) cannot be published here: left out with a warning, unless asked for by
        # name or nothing else is left (then BagError unknown_type, from read_bag)
        absent = {n: t.type_name for n, t in chosen.items() if not _importable(t.type_name)}
        if absent and not wanted & set(absent) and len(absent) < len(chosen):
            self.get_logger().warn(f'not replayed (no message package installed): {absent}')
            chosen = {n: t for n, t in chosen.items() if n not in absent}
        bag = read_bag(path, set(chosen))
        for note in bag.notes:
            self.get_logger().warn(note)
        self.schedule = ReplaySchedule(bag.messages, rate=rate,
                                       loop=self.get_parameter('loop').value)
        self._wait_s = self.get_parameter('wait_for_subscribers').value
        self._replay_publishers = {n: self.create_publisher(topics.message_class(t.type_name), n,
                                                            replay_qos(t, fast=rate == 0.0))
                                   for n, t in chosen.items()}
        clock_hz = self.get_parameter('clock').value
        self._clock_period_ns = int(round(1e9 / clock_hz)) if clock_hz > 0.0 else 0
        self._clock_pub = (self.create_publisher(ClockMsg, CLOCK_TOPIC, CLOCK_QOS)
                           if clock_hz > 0.0 else None)
        self.published = 0
        self.get_logger().info(f'replaying {len(self.schedule.messages)} messages on '
                               f'{len(chosen)} topics from {path} ({bag.describe()}) at rate '
                               f'{rate}{" (loop)" if self.schedule.loop else ""}'
                               f'{f", /clock at {clock_hz:g} Hz" if clock_hz > 0.0 else ""}')
        if not self.schedule.messages:
            # as ros2 bag play: nothing to play is no error, but said (a loop ends too)
            self.get_logger().warn(f'{path} holds no messages'
                                   f'{" on the chosen topics" if wanted else ""}: nothing to '
                                   'replay')

    def _wait_for_subscribers(self, executor, clock: Clock) -> None:
        """Spin until every volatile topic has a subscriber (transient_local ones need none)."""
        volatile = {n: p for n, p in self._replay_publishers.items()
                    if p.qos_profile.durability == DurabilityPolicy.VOLATILE}
        deadline = clock.now() + Duration(seconds=self._wait_s)
        while not self.stop.requested and clock.now() < deadline and any(
                p.get_subscription_count() == 0 for p in volatile.values()):
            executor.spin_once(timeout_sec=0.01)
        missing = [n for n, p in volatile.items() if p.get_subscription_count() == 0]
        if missing and self._wait_s > 0:
            self.get_logger().warn(f'no subscriber after {self._wait_s} s on {missing}; playing '
                                   'anyway')

    def _publish_clock(self, time_ns: int) -> None:
        msg = ClockMsg()
        msg.clock.sec, msg.clock.nanosec = divmod(max(int(time_ns), 0), 1_000_000_000)
        self._clock_pub.publish(msg)

    def _next_log_ns(self) -> int | None:
        """
        Return the log time of the next message to play, None when done.

        Log time of the next message to play (the schedule plays its messages in order, pass after
        pass), None when done.
        """
        messages = self.schedule.messages
        return None if self.schedule.done else messages[self.published % len(messages)].log_time_ns

    def play(self, executor) -> int:
        """
        Publish every due message until the schedule is done; returns how many were sent.

        With /clock: the recorded time of the first message first, then every clock period.
        """
        if not self.schedule.messages:
            return 0        # said at construction; no subscriber to wait for
        clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._wait_for_subscribers(executor, clock)
        recorded = None
        if self._clock_pub is not None and not self.schedule.done:
            rate = self.schedule.rate
            recorded = RecordedClock(self.schedule.messages[0].log_time_ns, max(rate, 0.0))
            self._publish_clock(self.schedule.messages[0].log_time_ns)
            # sim-time nodes take the recorded time before the first message (DDS does not
            # order messages across topics)
            until = clock.now() + Duration(nanoseconds=max(self._clock_period_ns, 50_000_000))
            while clock.now() < until:
                executor.spin_once(timeout_sec=0.01)
        start = clock.now().nanoseconds
        next_clock = self._clock_period_ns
        while rclpy.ok(context=self.context) and not self.stop.requested \
                and not self.schedule.done:
            now = clock.now().nanoseconds - start
            if recorded is not None and now >= next_clock:
                self._publish_clock(recorded.time_ns(now, self._next_log_ns()))
                period = self._clock_period_ns
                next_clock += period * max(1, (now - next_clock) // period + 1)
            due = self.schedule.due_time_ns()
            if due > now:
                wake = min(due, next_clock) if recorded is not None else due
                executor.spin_once(timeout_sec=min(max(wake - now, 0) / 1e9, 0.1))
                continue
            for msg in self.schedule.pop_due(now):
                if recorded is not None:
                    recorded.played(msg.log_time_ns, now)
                self._replay_publishers[msg.topic].publish(msg.data)
                self.published += 1
            executor.spin_once(timeout_sec=0.0)
        if recorded is not None and self.published:
            self._publish_clock(recorded.last_ns)      # the clock ends at the last message
        for pub in self._replay_publishers.values():
            pub.wait_for_all_acked(Duration(seconds=2.0))
        return self.published


def parse_arguments(argv: list[str]) -> list[Parameter]:
    """Parameter overrides from the command line (non-ROS arguments)."""
    parser = argparse.ArgumentParser(prog='replayer', description=__doc__.split('\n\n')[0])
    parser.add_argument('file', nargs='?',
                        help='.mcap/.db3 file, rosbag2 bag folder or ROS 1 .bag file')
    parser.add_argument('--rate', type=float,
                        help='rate factor (0: as fast as subscribers take them)')
    parser.add_argument('--loop', action='store_true', help='repeat forever')
    parser.add_argument('--topics', nargs='+', help='replay only these recorded topics')
    parser.add_argument('--wait-for-subscribers', type=float, metavar='S',
                        help='wait up to S s for a subscriber on every topic first')
    parser.add_argument('--clock', type=float, nargs='?', const=40.0, metavar='HZ',
                        help='publish /clock with the recorded time at HZ (default 40), '
                             'as ros2 bag play --clock')
    args = parser.parse_args(argv)
    overrides = []
    if args.file:
        overrides.append(Parameter('file', Parameter.Type.STRING, args.file))
    if args.rate is not None:
        overrides.append(Parameter('rate', Parameter.Type.DOUBLE, args.rate))
    if args.loop:
        overrides.append(Parameter('loop', Parameter.Type.BOOL, True))
    if args.topics:
        overrides.append(Parameter('topics', Parameter.Type.STRING_ARRAY, args.topics))
    if args.wait_for_subscribers is not None:
        overrides.append(Parameter('wait_for_subscribers', Parameter.Type.DOUBLE,
                                   args.wait_for_subscribers))
    if args.clock is not None:
        overrides.append(Parameter('clock', Parameter.Type.DOUBLE, args.clock))
    return overrides


def main(args=None) -> None:
    args = sys.argv if args is None else args
    overrides = parse_arguments(remove_ros_args(args)[1:])
    # SIGINT/SIGTERM set a flag (spin.init_stoppable, also one that came during the
    # imports): rclpy's own handler shut the context down under the node being built
    # ("rcl node's context is invalid", a traceback and exit 1; test_startup_signals)
    stop = init_stoppable(args)
    node = None
    try:
        node = ReplayerNode(parameter_overrides=overrides)
        node.stop = stop
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        count = node.play(executor)
        if stop.requested:
            node.get_logger().info(f'{stop.name()}: stopping after {count} messages')
        else:
            node.get_logger().info(f'replayed {count} messages')
    except ExternalShutdownException:
        pass
    except StartupError as e:  # a bad parameter value
        rclpy.logging.get_logger('replayer').fatal(f'cannot start ({e.reason}): {e}')
        sys.exit(1)
    except ValueError as e:  # RecordingError included
        reason = getattr(e, 'reason', None)           # BagError: machine-readable code
        what = f' ({reason})' if reason else ''
        rclpy.logging.get_logger('replayer').error(f'cannot replay{what}: {e}')
        sys.exit(2)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
