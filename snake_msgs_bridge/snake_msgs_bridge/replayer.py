"""replayer: publishes a recording's messages onto their topics, as recorded (raw bytes).

    replayer FILE [--rate R] [--loop] [--topics T ...] [--wait-for-subscribers S]
             [--ros-args -r /from:=/to ...]

FILE is a .mcap file or a bag folder. Messages keep their original spacing (log times)
scaled by 1/R (R = 1: original timing, 2: twice as fast); R = 0 publishes as fast as the
subscribers take them (reliable keep-all publishers: DDS flow control paces the replay).
Transient_local topics are republished as transient_local. With R = 0 a subscriber whose
queue is shallower than the burst can still drop messages (DDS keep-last readers); replay
tests therefore feed queries one at a time (see `replay.py`). --topics replays only those
(recorded names); ROS remapping (`--ros-args -r /snake/tip:=/old/tip`) moves a topic.
With --wait-for-subscribers S it first waits up to S seconds until every topic has a
subscriber. It exits 0 when the recording has been played (never with --loop), after the
reliable subscribers acknowledged the last messages.
"""
from __future__ import annotations

import argparse
import sys

import rclpy
import rclpy.logging
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args

from . import topics
from .parameters import NodeParameters
from .recording import RecordedTopic, ReplaySchedule, read_messages, read_topics
from .spin import StartupError

_RELIABILITY = {'reliable': ReliabilityPolicy.RELIABLE, 'best_effort': ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {'volatile': DurabilityPolicy.VOLATILE, 'transient_local': DurabilityPolicy.TRANSIENT_LOCAL}


def replay_qos(topic: RecordedTopic, fast: bool) -> QoSProfile:
    """Publisher QoS for a recorded topic: the stack's profile for its own topics, else the
    recorded offered profile (reliable by default); keep-all for volatile topics when `fast`."""
    stack = topics.topic_of(
        topic.name
    )  # recorded names are absolute: /joint_states, /left/joint_states
    known = stack.qos if stack is not None else None
    if known is not None:
        reliability, durability, depth = known.reliability, known.durability, known.depth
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
    except (ImportError, AttributeError):
        return False

class ReplayerNode(Node):
    """Publishers for a recording's topics and a schedule; `play(executor)` runs it."""

    def __init__(self, **kwargs):
        super().__init__('replayer', **kwargs)
        params = NodeParameters(self)
        params.declare('file', '', 'Recording to play: a .mcap file or a rosbag2 bag folder')
        params.declare(
            'rate',
            1.0,
            'Playback rate factor (1: original timing; 0: as fast as subscribers take ' 'them)',
            lo=0.0,
            hi=1000.0,
        )
        params.declare('loop', False, 'Repeat the recording forever')
        params.declare(
            'topics', Parameter.Type.STRING_ARRAY, 'Recorded topic names to replay (empty: all)'
        )
        params.declare(
            'wait_for_subscribers',
            0.0,
            'Wait up to this long (s) before playing until every topic ' 'has a subscriber',
            lo=0.0,
            hi=600.0,
        )
        path = self.get_parameter('file').value
        if not path:
            raise ValueError('parameter file is empty: give the recording to play')
        rate = self.get_parameter('rate').value
        wanted = set(self.get_parameter_or('topics', Parameter('topics', Parameter.Type.STRING_ARRAY, [])).value)
        recorded = read_topics(path)
        unknown = wanted - set(recorded)
        if unknown:
            raise ValueError(f'topics {sorted(unknown)} are not in {path} (it has {sorted(recorded)})')
        chosen = {n: t for n, t in recorded.items() if not wanted or n in wanted}
        # a type this install has no Python package for (e.g. the recorder's derived /tf,
        # tf2_msgs) cannot be published here: left out with a warning unless asked for
        absent = {n: t.type_name for n, t in chosen.items() if not _importable(t.type_name)}
        if absent and wanted & set(absent):
            raise ValueError(f'no message package here for {absent}')
        if absent:
            self.get_logger().warn(f'not replayed (no message package installed): {absent}')
            chosen = {n: t for n, t in chosen.items() if n not in absent}
        self.schedule = ReplaySchedule(read_messages(path, set(chosen)), rate=rate,
                                       loop=self.get_parameter('loop').value)
        self._wait_s = self.get_parameter('wait_for_subscribers').value
        self._replay_publishers = {n: self.create_publisher(topics.message_class(t.type_name), n,
                                                     replay_qos(t, fast=rate == 0.0))
                            for n, t in chosen.items()}
        self.published = 0
        self.get_logger().info(f'replaying {len(self.schedule.messages)} messages on {len(chosen)} topics '
                               f'from {path} at rate {rate}{" (loop)" if self.schedule.loop else ""}')

    def _wait_for_subscribers(self, executor, clock: Clock) -> None:
        """Spin until every volatile topic has a subscriber (transient_local ones need none)."""
        volatile = {n: p for n, p in self._replay_publishers.items()
                    if p.qos_profile.durability == DurabilityPolicy.VOLATILE}
        deadline = clock.now() + Duration(seconds=self._wait_s)
        while clock.now() < deadline and any(p.get_subscription_count() == 0 for p in volatile.values()):
            executor.spin_once(timeout_sec=0.01)
        missing = [n for n, p in volatile.items() if p.get_subscription_count() == 0]
        if missing and self._wait_s > 0:
            self.get_logger().warn(f'no subscriber after {self._wait_s} s on {missing}; playing anyway')

    def play(self, executor) -> int:
        """Publish every due message until the schedule is done; returns how many were sent."""
        clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._wait_for_subscribers(executor, clock)
        start = clock.now().nanoseconds
        while rclpy.ok(context=self.context) and not self.schedule.done:
            now = clock.now().nanoseconds - start
            due = self.schedule.due_time_ns()
            if due > now:
                executor.spin_once(timeout_sec=min((due - now) / 1e9, 0.1))
                continue
            for msg in self.schedule.pop_due(now):
                self._replay_publishers[msg.topic].publish(msg.data)
                self.published += 1
            executor.spin_once(timeout_sec=0.0)
        for pub in self._replay_publishers.values():
            pub.wait_for_all_acked(Duration(seconds=2.0))
        return self.published


def parse_arguments(argv: list[str]) -> list[Parameter]:
    """Parameter overrides from the command line (non-ROS arguments)."""
    parser = argparse.ArgumentParser(prog='replayer', description=__doc__.split('\n\n')[0])
    parser.add_argument('file', nargs='?', help='.mcap file or bag folder')
    parser.add_argument('--rate', type=float, help='rate factor (0: as fast as subscribers take them)')
    parser.add_argument('--loop', action='store_true', help='repeat forever')
    parser.add_argument('--topics', nargs='+', help='replay only these recorded topics')
    parser.add_argument('--wait-for-subscribers', type=float, metavar='S',
                        help='wait up to S s for a subscriber on every topic first')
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
        overrides.append(Parameter('wait_for_subscribers', Parameter.Type.DOUBLE, args.wait_for_subscribers))
    return overrides


def main(args=None) -> None:
    args = sys.argv if args is None else args
    overrides = parse_arguments(remove_ros_args(args)[1:])
    rclpy.init(args=args)
    node = None
    try:
        node = ReplayerNode(parameter_overrides=overrides)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        count = node.play(executor)
        node.get_logger().info(f'replayed {count} messages')
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except StartupError as e:  # a bad parameter value
        rclpy.logging.get_logger('replayer').fatal(f'cannot start ({e.reason}): {e}')
        sys.exit(1)
    except ValueError as e:  # RecordingError included
        rclpy.logging.get_logger('replayer').error(f'cannot replay: {e}')
        sys.exit(2)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
