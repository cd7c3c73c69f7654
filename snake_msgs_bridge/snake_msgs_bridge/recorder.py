"""
recorder.

Records topics to one MCAP file (ros2msg schemas, CDR, zstd chunks), capturing the bytes as they
came off the wire (raw subscriptions), so nothing is re-serialised.

    recorder [-o OUTPUT] [--compression zstd|lz4|none] [TOPIC ...] [--ros-args ...]

OUTPUT ending in `.mcap` is one file; anything else is a rosbag2 bag folder
(`OUTPUT/OUTPUT_0.mcap` + `metadata.yaml`), default `snake_<UTC time>`. With no TOPIC it
records every topic of the stack (`topics.ALL_TOPICS`). Topics with one known type are
subscribed at start, with the stack's QoS (transient_local ones receive the latched
message); others (an unknown name, or `/snake/teleop/cmd_vel` whose type is Twist or
TwistStamped) are subscribed once the graph shows a publisher, with the publishers' QoS.
SIGINT or SIGTERM finishes the file cleanly; a summary (messages per topic, duration,
size) is logged on exit. The same parameters can be given with `--ros-args -p`.

`RecorderNode` also works as a library: add it to an executor, spin, then `finish()`.
"""
from __future__ import annotations

import argparse
import sys
import time

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args

from . import topics
from .diagnostics import make_status, OK
from .parameters import NodeParameters
from .recording import COMPRESSION, RecordingSummary, RecordingWriter
from .spin import spin_node
from .tf_frames import TfDeriver

_RELIABILITY = {ReliabilityPolicy.RELIABLE: 'reliable',
                ReliabilityPolicy.BEST_EFFORT: 'best_effort'}
_DURABILITY = {DurabilityPolicy.VOLATILE: 'volatile',
               DurabilityPolicy.TRANSIENT_LOCAL: 'transient_local'}
_HISTORY = {HistoryPolicy.KEEP_LAST: 'keep_last', HistoryPolicy.KEEP_ALL: 'keep_all'}
_DRAIN_MAX = 1000   # messages taken per callback before other topics and timers get a turn


def qos_to_dict(qos: QoSProfile) -> dict:
    """Return the recording's QoS form (rosbag2 metadata names) of an rclpy profile."""
    return {'history': _HISTORY.get(qos.history, 'keep_last'), 'depth': int(qos.depth),
            'reliability': _RELIABILITY.get(qos.reliability, 'reliable'),
            'durability': _DURABILITY.get(qos.durability, 'volatile')}


def _known_types() -> dict[str, set[str]]:
    types: dict[str, set[str]] = {}
    for t in (*topics.ALL_TOPICS, topics.TELEOP_CMD_VEL_STAMPED):
        types.setdefault(t.name, set()).add(t.type_name)
    return types


def _default_output() -> str:
    return time.strftime('snake_%Y%m%d_%H%M%S', time.gmtime())


class RecorderNode(Node):
    """Subscribes (raw) to the chosen topics and writes every message to a RecordingWriter."""

    def __init__(self, **kwargs):
        super().__init__('recorder', **kwargs)
        params = NodeParameters(self)
        params.declare(
            'output',
            '',
            "Recording path: '<name>.mcap' for one file, else a rosbag2 bag folder "
            '(empty: snake_<UTC time> in the working directory)',
        )
        params.declare(
            'topics',
            Parameter.Type.STRING_ARRAY,
            'Topic names to record, resolved in the '
            "recorder's namespace (empty: every topic of the stack, topics.ALL_TOPICS)",
        )
        params.declare(
            'compression',
            'zstd',
            f'Chunk compression, one of {sorted(COMPRESSION)}',
            choices=sorted(COMPRESSION),
        )
        params.declare(
            'chunk_size',
            1 << 20,
            'Uncompressed chunk size (bytes) before a chunk is compressed ' 'and written',
            lo=1024,
            hi=1 << 30,
        )
        params.declare(
            'queue_depth',
            1000,
            'Subscription queue depth (messages) per topic; deep so bursts ' 'are not lost',
            lo=1,
            hi=100000,
        )
        params.declare(
            'discovery_period',
            0.1,
            'Period (s) of the graph check that subscribes to newly ' 'published topics',
            lo=0.01,
            hi=10.0,
        )

        output = self.get_parameter('output').value or _default_output()
        # default: every topic of the stack but the recorder's own status
        default = [t.name for t in topics.ALL_TOPICS if t is not topics.RECORDER_STATUS]
        wanted = list(self.get_parameter_or(
            'topics', Parameter('topics', Parameter.Type.STRING_ARRAY, [])).value) or default
        # names resolved in this node's namespace (and remappings): what is subscribed and recorded
        self._wanted = list(dict.fromkeys(self.resolve_topic_name(n) for n in wanted))
        self._depth = self.get_parameter('queue_depth').value
        self.writer = RecordingWriter(output, compression=self.get_parameter('compression').value,
                                      chunk_size=self.get_parameter('chunk_size').value)
        # /tf and /tf_static derived in process from the URDF and the joint states (tf_frames)
        self._tf = None
        description, joint_states = (self.resolve_topic_name(t.name)
                                     for t in (topics.ROBOT_DESCRIPTION, topics.JOINT_STATES))
        if {description, joint_states} <= set(self._wanted):
            self._tf = TfDeriver(description, joint_states)
            for name, type_name, qos, definition, meta, rihs in self._tf.topics():
                self.writer.add_topic(name, type_name, qos, rihs, definition=definition,
                                      metadata=meta)
        self._pending: list[str] = []
        self._raw_subscriptions = {}
        self._writes = {}   # topic -> its write(data, info)
        known = {self.resolve_topic_name(n): types for n, types in _known_types().items()}
        by_name = {self.resolve_topic_name(t.name): t for t in topics.ALL_TOPICS}
        for name in self._wanted:
            if len(known.get(name, ())) == 1:
                topic = by_name[name]
                self._subscribe(name, topic.type_name, topic.qos)
            else:
                self._pending.append(name)
        self._matched: dict[str, int] = {}
        self._status_pub = self.create_publisher(topics.RECORDER_STATUS.msg_class,
                                                 topics.RECORDER_STATUS.name,
                                                 topics.RECORDER_STATUS.qos)
        self.create_timer(self.get_parameter('discovery_period').value, self._report_matches)
        if self._pending:
            self._discover()
            self._discovery_timer = self.create_timer(self.get_parameter('discovery_period').value,
                                                      self._discover)
        self.get_logger().info(self._recording_sentence())

    def _recording_sentence(self) -> str:
        """
        Return the status sentence: how many topics go where, how many still wait.

        'Record N topics to PATH', N counting every wanted topic, and how many of them still wait
        for a publisher to show their type.
        """
        waiting = f' ({len(self._pending)} waiting for a publisher)' if self._pending else ''
        return f'recording {len(self._wanted)} topics to {self.writer.file_path}{waiting}'

    def _type_hash(self, name: str, type_name: str) -> str:
        """
        Return the type description hash ('RIHS01_<hex>') rosbag2 stores for a topic.

        Its publishers' (the first valid one), else this recorder's own subscription's (the same
        type support); '' when neither is known.
        """
        mine = [i for i in self.get_subscriptions_info_by_topic(name)
                if (i.node_name, i.node_namespace) == (self.get_name(), self.get_namespace())]
        for info in (*self.get_publishers_info_by_topic(name), *mine):
            text = str(info.topic_type_hash)
            if info.topic_type == type_name and text.startswith('RIHS'):
                return text
        return ''

    def _subscribe(self, name: str, type_name: str, qos: QoSProfile) -> None:
        profile = QoSProfile(depth=max(self._depth, qos.depth), history=HistoryPolicy.KEEP_LAST,
                             reliability=qos.reliability, durability=qos.durability)

        def write(data: bytes, info: dict) -> None:
            received = info.get('received_timestamp') or self.get_clock().now().nanoseconds
            self.writer.write(name, data, received, info.get('source_timestamp') or received)
            if self._tf is not None:
                for derived, blob in self._tf.feed(name, data):
                    self.writer.write(derived, blob, received, received)
                if self._tf.last_error:     # counted by reason in self._tf.errors
                    self.get_logger().warn(f'/tf not derived: {self._tf.last_error}',
                                           throttle_duration_sec=10.0)
                    self._tf.last_error = ''

        def on_message(data: bytes, info: dict) -> None:
            write(data, info)
            # drain what else is queued on this topic in one go: the executor's cost per
            # callback, not the writing, limits a Python recorder's throughput
            self._take_held(name)

        sub = self.create_subscription(topics.message_class(type_name), name, on_message, profile,
                                       raw=True)
        try:   # after subscribing: the subscription's own type hash is known then
            type_hash = self._type_hash(name, type_name)
            self.writer.add_topic(name, type_name, qos_to_dict(qos), type_hash)
        except Exception:
            self.destroy_subscription(sub)
            raise
        self._raw_subscriptions[name] = sub
        self._writes[name] = write

    def _take_held(self, name: str) -> None:
        """Write up to _DRAIN_MAX samples waiting in `name`'s reader (taken, not spun)."""
        sub, write = self._raw_subscriptions[name], self._writes[name]
        with sub.handle:
            for _ in range(_DRAIN_MAX):
                taken = sub.handle.take_message(sub.msg_type, True)
                if taken is None:
                    break
                write(*taken)

    def _discover(self) -> None:
        """Subscribe to pending topics that now have a publisher (its type and QoS)."""
        if not self._pending:
            return
        graph = dict(self.get_topic_names_and_types())
        for name in list(self._pending):
            types = graph.get(name, [])
            if len(types) != 1:
                if len(types) > 1:
                    self.get_logger().warn(f'{name} has several types {types}; not recorded',
                                           throttle_duration_sec=10.0)
                continue
            infos = self.get_publishers_info_by_topic(name)
            if not infos:
                continue
            offered = [i.qos_profile for i in infos]
            reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
            latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
            qos = QoSProfile(
                depth=max(q.depth for q in offered) or 1, history=HistoryPolicy.KEEP_LAST,
                reliability=(ReliabilityPolicy.RELIABLE if reliable
                             else ReliabilityPolicy.BEST_EFFORT),
                durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                            else DurabilityPolicy.VOLATILE))
            self._subscribe(name, types[0], qos)
            self._pending.remove(name)
            self.get_logger().info(f'recording {name} ({types[0]})')

    def _report_matches(self) -> None:
        """
        Publish (latched) how many publishers each recorded topic is matched to.

        Publish (latched) how many publishers each recorded topic is matched to (0 for one still
        waiting for a publisher), whenever that changes, so a client can wait until the recorder
        hears every publisher.
        """
        subs = self._raw_subscriptions
        matched = {name: subs[name].get_publisher_count() if name in subs else 0
                   for name in self._wanted}
        if matched != self._matched:
            self._matched = matched
            self._status_pub.publish(make_status(
                self.get_name(), self.get_clock().now().nanoseconds, OK,
                self._recording_sentence(), 'ok', matched))

    def finish(self) -> RecordingSummary:
        """
        Stop recording and close the file (idempotent); returns the summary.

        What the readers hold but no callback took yet is written first: a sample DDS has
        acknowledged was received, and a stop (Ctrl-C) right after it lost it (seen: the three
        messages of a publisher that had waited for their acknowledgement).
        """
        try:
            for name, sub in self._raw_subscriptions.items():
                self._take_held(name)
                self.destroy_subscription(sub)
        except Exception as e:   # (e.g. the context shut down from outside): close the file
            self.get_logger().warn(f'not all held messages written at the stop: {e}')
        finally:
            self._raw_subscriptions.clear()
            summary = self.writer.finish()
        return summary


def parse_arguments(argv: list[str]) -> list[Parameter]:
    """Parameter overrides from the command line (non-ROS arguments)."""
    parser = argparse.ArgumentParser(prog='recorder', description=__doc__.split('\n\n')[0])
    parser.add_argument('topics', nargs='*',
                        help='topics to record (default: every topic of the stack)')
    parser.add_argument('-o', '--output', help='.mcap file or bag folder to create')
    parser.add_argument('--compression', choices=sorted(COMPRESSION))
    args = parser.parse_args(argv)
    overrides = []
    if args.topics:
        overrides.append(Parameter('topics', Parameter.Type.STRING_ARRAY, args.topics))
    if args.output:
        overrides.append(Parameter('output', Parameter.Type.STRING, args.output))
    if args.compression:
        overrides.append(Parameter('compression', Parameter.Type.STRING, args.compression))
    return overrides


def main(args=None) -> None:
    args = sys.argv if args is None else args
    overrides = parse_arguments(remove_ros_args(args)[1:])
    # no rosout: the summary is logged after the context has shut down
    spin_node(
        lambda: RecorderNode(parameter_overrides=overrides, enable_rosout=False),
        args,
        logger_name='recorder',
        on_exit=lambda node: node.get_logger().info(node.finish().text()),
    )


if __name__ == '__main__':
    main()
