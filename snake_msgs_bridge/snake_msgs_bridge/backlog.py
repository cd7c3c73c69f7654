"""
A query node's request backlog: every request answered in order, or explicitly shed.

Used by ik_node and torque_node. The guarantees of `RequestBacklog`:

- Order: requests are answered (or shed) strictly in the order they were taken from the
  subscription, each exactly once.
- Depth: before each answer the node takes *everything* queued on the subscription
  (through the subscription's callback, as the executor would) into its own backlog, so
  the reader's keep-last history (deepened to `queue_depth`) is emptied whenever it runs.
  At most `queue_depth` requests wait in the backlog; beyond that the *oldest* are shed.
- Shedding: a shed request gets one ERROR status on the node's status topic, reason
  'shed', its header stamp copied from the request, saying how many newer requests wait
  (a request whose stamp is not a ROS time gets the usual 'bad_stamp' ERROR instead, with
  the stamp as sent). Nothing is ever dropped without a status.
- Budget: one callback answers from the backlog for at most `budget_s` seconds
  (`SERVE_BUDGET_S`, 0.02 s, by default; the request in progress when it runs out is
  finished), then yields to the executor so other callbacks (parameters, /joint_states)
  run; a guard condition brings it back to the rest of the backlog. The subscription is
  emptied again before every answer, so the reader's history never holds more than what
  arrives during one answer.
- Defects: should `answer` raise, that request gets an ERROR status 'internal_error' (the
  exception named) and the next one is answered.

The cost per executor callback (not the answer itself) limits a Python node's rate; taking
the queue in one go is what lets ik_node keep 1000 requests/s.
"""
from __future__ import annotations

from collections import deque
import time
from typing import Any, Callable, Mapping

from rclpy.node import Node

from .diagnostics import bad_stamp_status, ERROR, make_status
from .errors import MessageError
from .parameters import NodeParameters
from .stamps import time_to_ns
from .topics import deeper, Topic

#: Longest time (s) one callback answers queued requests before it yields to the executor.
SERVE_BUDGET_S = 0.02
#: Default of a query node's `queue_depth` parameter (requests).
DEFAULT_QUEUE_DEPTH = 1000
#: The status reason of a request dropped on purpose.
SHED_REASON = 'shed'


def declare_queue_depth(params: NodeParameters, default: int = DEFAULT_QUEUE_DEPTH) -> int:
    """
    Declare the read-only `queue_depth` parameter on a node (its NodeParameters).

    Range 1..100000 requests; returns its value.
    """
    return int(
        params.declare(
            'queue_depth',
            default,
            'History depth (requests) of the request subscription and the answer '
            'publishers, and the most requests the node keeps waiting (deeper than the topic '
            'default, so a '
            "burst is queued; beyond it the oldest waiting request gets an ERROR 'shed' status)",
            lo=1,
            hi=100000,
        )
    )


class RequestBacklog:
    """
    Feed the requests of `topic` to `answer(msg)` in order, shedding beyond `depth`.

    Subscribes for `node`; answers within a time budget, sheds the oldest beyond `depth`
    (see the module docstring).

    answer: publishes exactly one status (and any answer) for a request; it runs on the
        executor's thread, never concurrently with itself.
    status_publisher: the node's status publisher, for 'shed' (and 'bad_stamp') statuses.
    depth: queue_depth (requests): the subscription's history depth and the backlog's limit.
    shed_values: extra key/values of a shed status for a request (e.g. the node's usual
        failure keys), besides 'reason'; frame_id: the header frame of a shed status.
    budget_s: longest time (s) one callback answers before yielding.
    decode: when given, the subscription takes requests raw (serialized CDR) and
        `decode(raw)` turns each into what `answer` and `shed_values` get (e.g.
        cdr_trajectory.decode_joint_trajectory: rclpy's message conversion is then skipped;
        it must have header.stamp). A request it cannot decode (MessageError) gets an ERROR
        status with that reason, stamped 0.
    """

    def __init__(self, node: Node, topic: Topic, answer: Callable[[Any], None], status_publisher,
                 depth: int, shed_values: Callable[[Any], Mapping[str, object]] | None = None,
                 frame_id: str = '', budget_s: float = SERVE_BUDGET_S,
                 decode: Callable[[bytes], Any] | None = None):
        if depth < 1:
            raise ValueError(f'queue_depth must be at least 1, got {depth}')
        self._node, self._answer, self._status_pub = node, answer, status_publisher
        self.depth, self.budget_s = int(depth), float(budget_s)
        self._shed_values, self._frame_id = shed_values, frame_id
        self._backlog: deque = deque()
        self._serving = False
        self._decode = decode
        self.subscription = node.create_subscription(topic.msg_class, topic.name, self._on_request,
                                                     deeper(topic.qos,
                                                            self.depth), raw=decode is not None)
        self._resume = node.create_guard_condition(self._serve)

    def __len__(self) -> int:
        """Count the requests waiting in the backlog."""
        return len(self._backlog)

    def _on_request(self, msg) -> None:
        self._backlog.append(msg)
        if not self._serving:
            self._serve()

    def _serve(self) -> None:
        """
        Answer from the backlog in order for up to budget_s.

        Before each answer, take every request queued on the subscription into the backlog (each
        through the subscription's callback, as the executor would) and shed the oldest beyond the
        depth.
        """
        backlog = self._backlog
        self._serving = True
        try:
            deadline = time.perf_counter() + self.budget_s
            while True:
                self._take_queued()
                if len(backlog) > self.depth:
                    self._node.get_logger().warning(
                        f'overloaded: shedding {len(backlog) - self.depth} requests beyond '
                        f'queue_depth {self.depth}',
                        throttle_duration_sec=1.0)
                while len(backlog) > self.depth:
                    if (msg := self._decoded(backlog.popleft())) is not None:
                        self._shed(msg, len(backlog))
                if not backlog or time.perf_counter() > deadline:
                    break
                if (msg := self._decoded(backlog.popleft())) is not None:
                    self._answer_one(msg)
        finally:
            self._serving = False
        if backlog:
            self._resume.trigger()

    def _take_queued(self) -> None:
        sub = self.subscription
        with sub.handle:
            while (taken := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                sub.callback(taken[0])

    def _decoded(self, request):
        """Return the request as `answer` takes it; None (answered by an ERROR) if undecodable."""
        if self._decode is None:
            return request
        try:
            return self._decode(request)
        except MessageError as e:
            self._node.get_logger().error(
                f'undecodable request ({e.reason}): {e}',
                throttle_duration_sec=1.0)
            self._status_pub.publish(make_status(self._node.get_name(), 0, ERROR,
                                                 f'undecodable request: {e}',
                                                 e.reason, frame_id=self._frame_id))
            return None

    def _answer_one(self, msg) -> None:
        """
        answer(msg).

        Should it raise, the request still gets one ERROR status ('internal_error') and the node
        goes on with the next one.
        """
        try:
            self._answer(msg)
        except Exception as e:   # a defect, not bad input: the request is answered, the node lives
            self._node.get_logger().error(
                f'internal error answering a request: {type(e).__name__}: {e}')
            name = self._node.get_name()
            status = bad_stamp_status(name, msg.header.stamp) or make_status(
                name, time_to_ns(
                    msg.header.stamp), ERROR, f'internal error: {type(e).__name__}: {e}',
                'internal_error', frame_id=self._frame_id)
            self._status_pub.publish(status)

    def _shed(self, msg, waiting: int) -> None:
        name = self._node.get_name()
        if (bad := bad_stamp_status(name, msg.header.stamp)) is not None:
            self._status_pub.publish(bad)   # not a ROS time: answered with the stamp as sent
            return
        values = self._shed_values(msg) if self._shed_values is not None else None
        self._status_pub.publish(make_status(
            name, time_to_ns(msg.header.stamp), ERROR,
            f'not answered: {name} is overloaded ({waiting} newer requests waiting, queue_depth '
            f'{self.depth})',
            SHED_REASON, values, frame_id=self._frame_id))
