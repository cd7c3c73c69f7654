"""Replay tests as a library: feed a recording's inputs to fresh nodes and compare their
outputs with the recorded outputs.

Queries and answers are matched by `header.stamp`, the stack's query identity (every answer
and status carries its query's stamp), never by arrival order or timing. Inputs are fed in
recorded order, no earlier than their recorded spacing (so time-dependent nodes, e.g. a
planner streaming a motion, see the same gaps), and each query waits for all of its
recorded answers before the next input goes out. State inputs (e.g. /joint_states) are
published as they come and then republished periodically, as a live publisher would.

The recording may be any bag `bags.read_bag` reads (.mcap, .db3, a rosbag2 folder of
either storage, a ROS 1 .bag). With `clock=True` the replay also publishes /clock with
the recorded time (the log time of the input last fed, advancing with the wall clock
until the next input's), so nodes made with use_sim_time=True live in recorded time,
as under `replayer --clock`.

`diff_messages` compares two messages field by field (floats within a tolerance;
DiagnosticStatus key/values by key, numerically where both parse as numbers), skipping
named fields and status keys that legitimately change from run to run (timings).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Iterable, Sequence

from rclpy.serialization import deserialize_message

from rosgraph_msgs.msg import Clock as ClockMsg

from ..bags import read_bag
from .probe import Probe
from ..recording import RecordedMessage
from ..replayer import CLOCK_QOS, CLOCK_TOPIC
from ..stamps import time_to_ns
from ..topics import Topic, message_class


def _absolute(name: str) -> str:
    return name if name.startswith('/') else '/' + name


def stamp_of(msg) -> int | None:
    header = getattr(msg, 'header', None)
    if header is not None:
        return time_to_ns(header.stamp)
    markers = getattr(msg, 'markers', None)          # MarkerArray: the first marker's stamp
    if markers:
        return time_to_ns(markers[0].header.stamp)
    return None


@dataclass
class Exchange:
    """One replayed query: its stamp (ns), the recorded and the replayed answers per topic."""

    stamp_ns: int
    query_topic: str
    recorded: dict[str, list] = field(default_factory=dict)
    replayed: dict[str, list] = field(default_factory=dict)


class QueryReplay:
    """Replays `path`'s queries (and state inputs) through `probe` into nodes already added
    to the probe's executor (or running as processes on its domain).

    queries: (query Topic, the Topics answering it) pairs (answers carry the query's stamp).
    state: input Topics republished every `state_period` s (the last recorded message).
    clock: also publish /clock with the recorded time (every `state_period` s and before
    each input).
    """

    def __init__(self, probe: Probe, path, queries: Sequence[tuple[Topic, Sequence[Topic]]],
                 state: Sequence[Topic] = (), state_period: float = 0.05, clock: bool = False):
        self.probe = probe
        # names as recorded: absolute (Topic.resolved(); a bag's names are made absolute too)
        self.queries = {q.resolved(): (q, tuple(answers)) for q, answers in queries}
        self.state = {t.resolved(): t for t in state}
        names = set(self.queries) | set(self.state)
        answer_topics = {a.resolved(): a
                         for _, answers in self.queries.values() for a in answers}
        recorded = read_bag(path, set()).topics
        in_bag = {_absolute(n): n for n in recorded}
        missing = names - set(in_bag)
        if missing:
            raise ValueError(f'{path} has no recorded {sorted(missing)}')
        wanted = {in_bag[n] for n in (names | set(answer_topics)) & set(in_bag)}
        bag = read_bag(path, wanted)
        messages = [replace(m, topic=_absolute(m.topic)) for m in bag.messages]
        self.inputs = [m for m in messages if m.topic in names]
        self._answers: dict[str, dict[int, list]] = {name: {} for name in answer_topics}
        for m in (m for m in messages if m.topic in answer_topics):
            msg = deserialize_message(m.data, message_class(m.type_name))
            self._answers[m.topic].setdefault(stamp_of(msg), []).append(msg)
        self._live: dict[str, dict[int, list]] = {name: {} for name in answer_topics}
        for name, topic in answer_topics.items():
            self.probe.node.create_subscription(topic.msg_class, topic.name, self._collector(name),
                                                topic.qos)
        self._last_state: dict[str, bytes] = {}
        self._state_period = state_period
        self._clock_pub = (probe.node.create_publisher(ClockMsg, CLOCK_TOPIC, CLOCK_QOS)
                           if clock else None)
        # (log time, wall ns): the recorded time at a wall time
        self._recorded = (self.inputs[0].log_time_ns if self.inputs else 0, 0)
        self._next_log_ns: int | None = None

    def _collector(self, name: str):
        def collect(msg) -> None:
            self._live[name].setdefault(stamp_of(msg), []).append(msg)
        return collect

    def _publish_clock(self) -> None:
        """/clock: the recorded time now (see the module doc)."""
        log_ns, wall_ns = self._recorded
        now = log_ns + max(self.probe.node.get_clock().now().nanoseconds - wall_ns, 0)
        if self._next_log_ns is not None:
            now = min(now, self._next_log_ns)
        msg = ClockMsg()
        msg.clock.sec, msg.clock.nanosec = divmod(now, 1_000_000_000)
        self._clock_pub.publish(msg)

    def _fed(self, m: RecordedMessage, index: int) -> None:
        """Recorded time is at input `index` (m) now; /clock shows it before m goes out."""
        self._recorded = (m.log_time_ns, self.probe.node.get_clock().now().nanoseconds)
        later = self.inputs[index + 1:index + 2]
        self._next_log_ns = later[0].log_time_ns if later else None
        if self._clock_pub is not None:
            self._publish_clock()

    def _republish_state(self) -> None:
        if self._clock_pub is not None:
            self._publish_clock()
        for name, data in self._last_state.items():
            self.probe.publish(self.state[name], data)

    def wait_for_nodes(self, timeout: float = 20.0) -> bool:
        """Spin until every input topic has a subscriber."""
        topics_in = [t for t, _ in self.queries.values()] + list(self.state.values())
        return all(self.probe.wait_for_subscribers(t, timeout=timeout) for t in topics_in)

    def run(self, timeout: float = 20.0) -> list[Exchange]:
        """Feed every input; returns one Exchange per query, in recorded order. Raises
        TimeoutError if a query's answers do not all arrive within `timeout` s."""
        probe = self.probe
        clock = probe.node.get_clock()
        timer = probe.node.create_timer(self._state_period, self._republish_state)
        exchanges = []
        try:
            start_wall, start_log = clock.now().nanoseconds, self.inputs[0].log_time_ns if self.inputs else 0
            if self._clock_pub is not None and self.inputs:
                self._recorded = (self.inputs[0].log_time_ns, clock.now().nanoseconds)
                self._next_log_ns = self.inputs[0].log_time_ns
                self._publish_clock()
                probe.spin_for(self._state_period)      # the nodes take the recorded time first
            for index, m in enumerate(self.inputs):
                wait = (start_wall + (m.log_time_ns - start_log) - clock.now().nanoseconds) * 1e-9
                if wait > 0.0:
                    probe.spin_for(wait)       # no earlier than the recorded spacing
                self._fed(m, index)
                if m.topic in self.state:
                    self._last_state[m.topic] = m.data
                    probe.publish(self.state[m.topic], m.data)
                    continue
                # later inputs keep their recorded spacing from this query, however late it went
                start_wall, start_log = clock.now().nanoseconds, m.log_time_ns
                exchanges.append(self._query(m, timeout))
        finally:
            probe.node.destroy_timer(timer)
        return exchanges

    def _query(self, m: RecordedMessage, timeout: float) -> Exchange:
        topic, answers = self.queries[m.topic]
        stamp = stamp_of(deserialize_message(m.data, topic.msg_class))
        names = [a.resolved() for a in answers]
        expected = {a: self._answers[a].get(stamp, []) for a in names}
        self.probe.publish(topic, m.data)
        done = self.probe.spin_until(lambda: all(
            len(self._live[a].get(stamp, [])) >= len(expected[a]) for a in expected), timeout)
        replayed = {a: list(self._live[a].get(stamp, [])) for a in expected}
        if not done:
            counts = {a: (len(replayed[a]), len(expected[a])) for a in expected}
            raise TimeoutError(f'query on {m.topic} stamped {stamp}: answers (got, recorded) {counts}')
        return Exchange(stamp, m.topic, expected, replayed)


def _numbers(text: str) -> list[float] | None:
    try:
        return [float(v) for v in text.split(',')] if text else None
    except ValueError:
        return None


def _close(a: float, b: float, atol: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return a == b or abs(a - b) <= atol


def diff_messages(a, b, atol: float = 0.0, ignore_fields: Iterable[str] = (),
                  ignore_keys: Iterable[str] = (), path: str = '') -> list[str]:
    """Paths where messages a and b differ (empty: equal). Floats may differ by `atol`;
    fields named in ignore_fields and DiagnosticStatus keys in ignore_keys are skipped."""
    ignore_fields, ignore_keys = frozenset(ignore_fields), frozenset(ignore_keys)
    if hasattr(a, 'get_fields_and_field_types'):
        if type(a) is not type(b):
            return [f'{path}: {type(a).__name__} != {type(b).__name__}']
        fields = a.get_fields_and_field_types()
        if set(fields) == {'key', 'value'} and type(a).__name__ == 'KeyValue':
            return _diff_key_value(a, b, atol, path)
        if type(a).__name__ == 'DiagnosticStatus':
            out = []
            for name in fields:
                if name == 'values' or name in ignore_fields:
                    continue
                out += diff_messages(getattr(a, name), getattr(b, name), atol, ignore_fields, ignore_keys,
                                     f'{path}.{name}')
            va = {kv.key: kv for kv in a.values if kv.key not in ignore_keys}
            vb = {kv.key: kv for kv in b.values if kv.key not in ignore_keys}
            if set(va) != set(vb):
                return out + [f'{path}.values: keys {sorted(va)} != {sorted(vb)}']
            for key in va:
                out += _diff_key_value(va[key], vb[key], atol, f'{path}.values[{key}]')
            return out
        out = []
        for name in fields:
            if name not in ignore_fields:
                out += diff_messages(getattr(a, name), getattr(b, name), atol, ignore_fields, ignore_keys,
                                     f'{path}.{name}')
        return out
    if isinstance(a, (str, bytes)) or isinstance(b, (str, bytes)):
        return [] if a == b else [f'{path}: {a!r} != {b!r}']
    if isinstance(a, float) or isinstance(b, float):
        return [] if _close(float(a), float(b), atol) else [f'{path}: {a!r} != {b!r}']
    if hasattr(a, '__len__') and hasattr(b, '__len__'):
        if len(a) != len(b):
            return [f'{path}: length {len(a)} != {len(b)}']
        out = []
        for i, (x, y) in enumerate(zip(a, b)):
            out += diff_messages(x, y, atol, ignore_fields, ignore_keys, f'{path}[{i}]')
        return out
    return [] if a == b else [f'{path}: {a!r} != {b!r}']


def _diff_key_value(a, b, atol: float, path: str) -> list[str]:
    if a.key != b.key:
        return [f'{path}: key {a.key!r} != {b.key!r}']
    na, nb = _numbers(a.value), _numbers(b.value)
    if na is not None and nb is not None and len(na) == len(nb):
        return [] if all(_close(x, y, atol) for x, y in zip(na, nb)) else [f'{path}: {a.value} != {b.value}']
    return [] if a.value == b.value else [f'{path}: {a.value!r} != {b.value!r}']
