"""
Subscriptions read on demand: the executor never wakes for their messages.

A node that only needs the latest sample of a busy topic (/joint_states at 100 Hz, or the
command stream) pays rclpy's per-message cost (a wake-up of the executor, a Python message
built field by field, a callback) for every sample it will never look at. An
OnDemandSubscription keeps the samples in the DDS reader's history (KEEP_LAST `depth`)
and takes them, serialized, only when `poll()` is called: the newest is decoded (and
cached) only when `latest()` asks for it.

The subscription sits in a callback group that never lets an executor run it, so rclpy's
executors leave it out of their wait sets (rclpy's EventsExecutor does not consult callback
groups the same way: do not spin a node holding one with it; spin.executor_for never
does).

Times are the middleware's reception times (system clock, ns, from the message info;
the time of taking if the middleware does not report them).
"""

from __future__ import annotations

import struct
import threading
import time

from rclpy.callback_groups import CallbackGroup
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message

from .topics import Topic


class _NeverGroup(CallbackGroup):
    """A callback group none of whose entities an executor may run."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


def is_on_demand(subscription) -> bool:
    """Whether an rclpy Subscription belongs to an OnDemandSubscription (no executor runs it)."""
    return isinstance(subscription.callback_group, _NeverGroup)


def _never_called(_msg) -> None:  # pragma: no cover - the group never lets it run
    raise AssertionError('an on-demand subscription was run by an executor')


def header_stamp(raw: bytes) -> tuple[int, int]:
    """
    (sec, nanosec) of a serialized message that starts with a std_msgs/Header (CDR.

    4 bytes of encapsulation, then the stamp; little or big endian as it says).
    """
    endian = '<' if raw[1] & 1 else '>'
    return struct.unpack_from(endian + 'iI', raw, 4)


class OnDemandSubscription:
    """
    The samples of `topic` (a topics.Topic) kept unread until poll(); thread-safe.

    The reader has the topic's QoS, or `qos` (bench/joint_state_readers.py: best effort),
    with `depth` history when given.

    poll() takes every sample waiting (at most `depth`; older ones are dropped by the
    reader) and returns their (raw bytes, reception time ns) in arrival order; it also
    tracks the reception time of the newest and the longest gap between consecutive ones
    since `reset_gap()` (a poll that finds the history full counts no gap before its first
    sample: older ones may have been dropped unread).
    """

    def __init__(self, node, topic: Topic, depth: int | None = None,
                 qos: QoSProfile | None = None):
        qos = topic.qos if qos is None else qos
        if depth is not None:
            qos = QoSProfile(depth=depth, history=qos.history, reliability=qos.reliability,
                             durability=qos.durability)
        self.topic = topic
        self._sub = node.create_subscription(
            topic.msg_class, topic.name, _never_called, qos, callback_group=_NeverGroup(), raw=True
        )
        self._lock = threading.Lock()
        self._depth = int(qos.depth)
        self._fresh = True
        self._raw: bytes | None = None
        self._decoded = None
        self.received_ns: int | None = None  # reception time of the newest sample taken
        self.max_gap_ns = 0  # longest gap between receptions since reset_gap()

    def poll(self) -> list[tuple[bytes, int]]:
        taken = []
        with self._lock:
            handle = self._sub.handle
            with handle:
                while True:
                    got = handle.take_message(self._sub.msg_type, True)
                    if got is None:
                        break
                    raw, info = got
                    ns = int(info.get('received_timestamp') or 0) or time.time_ns()
                    taken.append((raw, ns))
            # a full history may have dropped older samples: no gap is known before its first
            previous = None if len(taken) >= self._depth or self._fresh else self.received_ns
            for raw, ns in taken:
                if previous is not None:
                    self.max_gap_ns = max(self.max_gap_ns, ns - previous)
                previous = self.received_ns = ns
            if taken:
                self._fresh = False
            if taken:
                self._raw, self._decoded = taken[-1][0], None
        return taken

    def reset_gap(self) -> None:
        """Start watching for gaps afresh (from the next sample taken on)."""
        with self._lock:
            self.max_gap_ns, self._fresh = 0, True

    def silence_ns(self, now_ns: int | None = None) -> int | None:
        """
        Return the longest silence (ns) since reset_gap(); None before any sample.

        The largest gap between receptions or the time since the newest, whichever is longer.
        """
        with self._lock:
            if self.received_ns is None:
                return None
            now_ns = time.time_ns() if now_ns is None else now_ns
            return max(self.max_gap_ns, now_ns - self.received_ns)

    def latest(self):
        """
        Return the newest sample taken so far, decoded; None before any.

        Cached until a newer one is taken.
        """
        with self._lock:
            if self._raw is not None and self._decoded is None:
                self._decoded = deserialize_message(self._raw, self._sub.msg_type)
            return self._decoded

    def forget(self) -> None:
        """Drop the newest sample (latest() is None until another one is taken)."""
        with self._lock:
            self._raw, self._decoded, self.received_ns, self.max_gap_ns, self._fresh = (
                None,
                None,
                None,
                0,
                True,
            )
