"""Flood a query node at a fixed rate and account for every query (tests and bench/flood.py).

Each query carries a unique, increasing stamp; the node must answer each with exactly one
status carrying that stamp, in order. A query is *answered* (OK or ERROR), *shed* (a status
whose reason says the node dropped it on purpose: 'shed', 'overloaded', 'queue_full') or
*lost* (no status at all: the failure this measures). The publisher has a deep history so
that the client itself never overwrites an unsent query. Resident memory of the node's
process is sampled from /proc/<pid>/status (VmRSS).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from rclpy.qos import QoSProfile
from snake_description import default_model
from snake_description.paths import paper_circle
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import status_level, status_values
from snake_msgs_bridge.geometry import array_to_point_stamped
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.trajectory import arrays_to_joint_trajectory

SHED_REASONS = ('shed', 'overloaded', 'queue_full')


def rss_kib(pid: int) -> int:
    """Resident set size of a process (KiB), from /proc/<pid>/status."""
    with open(f'/proc/{pid}/status', encoding='ascii') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    raise RuntimeError(f'no VmRSS for pid {pid}')


@dataclass
class FloodResult:
    rate_hz: float
    duration_s: float
    sent: int = 0
    answered: int = 0
    errors: int = 0
    shed: int = 0
    lost: int = 0
    duplicates: int = 0
    out_of_order: int = 0
    send_rate_hz: float = 0.0
    latencies_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rss_kib: list = field(default_factory=list)

    @property
    def rss_growth_mib(self) -> float:
        return (self.rss_kib[-1] - self.rss_kib[0]) / 1024 if len(self.rss_kib) >= 2 else float('nan')

    def latency_ms(self, q: float) -> float:
        return float(np.percentile(self.latencies_s, q) * 1e3) if self.latencies_s.size else float('nan')


def flood(probe, request_topic, status_topic, make_request, rate_hz: float, duration_s: float,
          pid: int | None = None, drain_s: float = 30.0, base_ns: int = 10 ** 18) -> FloodResult:
    """Send make_request(i, stamp_ns) at rate_hz for duration_s through `probe`, then wait
    (up to drain_s without progress) for the statuses. pid: the node's process, for RSS."""
    depth = int(rate_hz * duration_s) + 1000
    pub = probe.node.create_publisher(request_topic.msg_class, request_topic.name,
                                      QoSProfile(depth=depth, reliability=request_topic.qos.reliability,
                                                 durability=request_topic.qos.durability))
    got, sent_at = [], {}
    probe.node.create_subscription(status_topic.msg_class, status_topic.name,
                                   lambda m: got.append((time.monotonic(), m)),
                                   QoSProfile(depth=depth, reliability=status_topic.qos.reliability))
    assert probe.spin_until(lambda: pub.get_subscription_count() > 0, 20.0), f'nobody serves {request_topic.name}'
    assert probe.spin_until(lambda: probe.node.count_publishers(status_topic.name) > 0, 20.0)
    probe.spin_for(0.5)     # let the status subscription match before the first query
    result = FloodResult(rate_hz, duration_s)
    if pid:
        result.rss_kib.append(rss_kib(pid))
    total = int(rate_hz * duration_s)
    t0 = time.monotonic()
    next_rss = t0 + 1.0

    def tick():
        nonlocal next_rss
        now = time.monotonic()
        due = min(total, int((now - t0) * rate_hz) + 1)
        while len(sent_at) < due:
            i = len(sent_at)
            stamp = base_ns + i
            sent_at[stamp] = time.monotonic()
            pub.publish(make_request(i, stamp))
        if pid and now >= next_rss:
            result.rss_kib.append(rss_kib(pid))
            next_rss = now + 1.0

    timer = probe.node.create_timer(0.002, tick)
    probe.spin_until(lambda: len(sent_at) >= total, duration_s * 3 + 10.0)
    elapsed = time.monotonic() - t0
    probe.node.destroy_timer(timer)
    result.sent = len(sent_at)
    result.send_rate_hz = result.sent / elapsed
    last, last_change = -1, time.monotonic()
    while len(got) < result.sent and time.monotonic() - last_change < drain_s:
        probe.spin_until(lambda: len(got) >= result.sent, 0.5)
        if len(got) != last:
            last, last_change = len(got), time.monotonic()
    if pid:
        result.rss_kib.append(rss_kib(pid))
    seen, latencies, previous = set(), [], -1
    for t_recv, m in got:
        stamp = time_to_ns(m.header.stamp)
        if stamp not in sent_at:
            continue
        if stamp in seen:
            result.duplicates += 1
            continue
        seen.add(stamp)
        if stamp < previous:
            result.out_of_order += 1
        previous = max(previous, stamp)
        reason = status_values(m).get('reason', '')
        if reason in SHED_REASONS:
            result.shed += 1
        else:
            result.answered += 1
            result.errors += status_level(m) != 0
            latencies.append(t_recv - sent_at[stamp])
    result.lost = result.sent - len(seen)
    result.latencies_s = np.array(latencies)
    probe.node.destroy_publisher(pub)
    return result


MODEL = default_model()
CIRCLE = np.asarray(paper_circle(100))


def ik_request(i: int, stamp_ns: int):
    """Return IK query i (PointStamped, base_link, m): the paper circle's points in turn."""
    return array_to_point_stamped(CIRCLE[i % len(CIRCLE)], stamp_ns, topics.BASE_FRAME)


def torque_request(i: int, stamp_ns: int):
    """Return torque query i: a 5-point JointTrajectory (m, rad; s) varying with i."""
    q = np.tile(np.linspace(-0.5, 0.5, 6) * ((i % 7) / 7.0), (5, 1))
    q[:, 0] = 0.001
    return arrays_to_joint_trajectory(MODEL.joint_names, 0.01 * np.arange(5), q,
                                      np.full((5, 6), 0.3), np.full((5, 6), -1.0),
                                      stamp_ns=stamp_ns)
