"""
A client node with its own rclpy Context, driven without a clock.

Publish, collect, and spin until a condition holds or a timeout passes. Tests and the demo
talk to nodes with it.
"""
from __future__ import annotations

import time
from typing import Callable

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from ..topics import deeper, Topic


class Probe:
    """
    Owns a private Context, one node and one executor. Use as a context manager.

    Other nodes (e.g. a node under test) can be added to the same executor with add_node().
    """

    def __init__(self, name: str = 'snake_probe'):
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: dict[str, list] = {}
        self._publishers = {}

    def __enter__(self) -> 'Probe':
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def add_node(self, node: Node) -> None:
        self.executor.add_node(node)

    def subscribe(self, topic: Topic, depth: int | None = None) -> list:
        """
        Collect every message of `topic` into the returned (live) list.

        depth: at least this history (topics.deeper: reliability and durability kept),
        so that a loaded test process taking bursts late loses none of a fast stream.
        """
        box = self.received.setdefault(topic.name, [])
        qos = topic.qos if depth is None else deeper(topic.qos, depth)
        self.node.create_subscription(topic.msg_class, topic.name, box.append, qos)
        return box

    def publisher(self, topic: Topic):
        if topic.name not in self._publishers:
            self._publishers[topic.name] = self.node.create_publisher(
                topic.msg_class, topic.name, topic.qos)
        return self._publishers[topic.name]

    def publish(self, topic: Topic, msg) -> None:
        self.publisher(topic).publish(msg)

    def spin_until(self, condition: Callable[[], bool], timeout: float) -> bool:
        """Spin until condition() is true (returns True) or `timeout` s pass (returns False)."""
        deadline = time.monotonic() + timeout
        while not condition():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            self.executor.spin_once(timeout_sec=min(0.05, remaining))
        return True

    def spin_for(self, duration: float) -> None:
        """Process callbacks for `duration` s (to collect a stream, not to wait for readiness)."""
        self.spin_until(lambda: False, duration)

    def publish_until(self, topic: Topic, msg_of: Callable[[], object],
                      condition: Callable[[], bool], timeout: float,
                      period: float = 1.0) -> bool:
        """
        Publish msg_of() every `period` s until condition() holds (True) or `timeout` s pass.

        A round trip that proves the answer path: the graph (wait_for_publishers) and our
        reader can list a node's writer before that writer has matched our reader, and what
        it publishes on a volatile topic before then is lost to us.
        """
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.publish(topic, msg_of())
            if self.spin_until(condition, min(period, max(0.0, deadline - time.monotonic()))):
                return True
        return condition()

    def wait_for_subscribers(self, topic: Topic, count: int = 1, timeout: float = 10.0) -> bool:
        """Spin until `topic` has at least `count` subscribers (our publisher sees them)."""
        pub = self.publisher(topic)
        return self.spin_until(lambda: pub.get_subscription_count() >= count, timeout)

    def wait_for_publishers(self, topic: Topic, count: int = 1, timeout: float = 10.0) -> bool:
        return self.spin_until(lambda: self.node.count_publishers(topic.name) >= count, timeout)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
