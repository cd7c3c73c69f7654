"""`./snake demo --hosts 3`: the same study with the nodes on three hosts (network
namespaces robot / compute / operator, snake_msgs_bridge.netns), the demo's driver and the
recorder on `operator`, real DDS over UDP between them, and the cross-host round trips.

Needs root (ip netns). The namespaces are removed at the end, and a killed run's at the next
start (netns.remove_stale).
"""

from __future__ import annotations

import time

import numpy as np
from snake_description.paths import paper_circle
from snake_msgs_bridge import topics
from snake_msgs_bridge.geometry import array_to_point_stamped
from snake_msgs_bridge.netns import PLACEMENT, HostNetwork
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.testing.probe import Probe

# Stamps of the round-trip probes: outside every case's range (drive.CASE_STAMP * (c + 1) + k).
ROUND_TRIP_STAMP = 900_000_000


def wrappers(net: HostNetwork | None) -> dict[str, list[str]]:
    """Per node name, the command prefix that starts it on its host (none on one host)."""
    return {} if net is None else {name: net[role].command([]) for name, role in PLACEMENT.items()}


def round_trips(probe: Probe, n: int = 50, timeout: float = 10.0) -> dict:
    """`n` IK requests from here (operator) to ik_node (compute), one at a time: round trip
    to its solution (ms) — study.json's `round_trips`."""
    got: dict[int, float] = {}
    probe.node.create_subscription(
        topics.IK_SOLUTION.msg_class,
        topics.IK_SOLUTION.name,
        lambda m: got.setdefault(time_to_ns(m.header.stamp), time.monotonic()),
        topics.IK_SOLUTION.qos,
    )
    rtt = []
    for k, p in enumerate(paper_circle(n)):
        stamp = ROUND_TRIP_STAMP + k
        t0 = time.monotonic()
        probe.publish(topics.IK_REQUEST, array_to_point_stamped(p, stamp, topics.BASE_FRAME))
        if probe.spin_until(lambda: stamp in got, timeout):
            rtt.append((got[stamp] - t0) * 1e3)
    r = np.array(rtt)
    return {
        'ik_requests': n,
        'ik_answered': len(rtt),
        'ik_median_ms': float(np.median(r)) if rtt else None,
        'ik_p99_ms': float(np.percentile(r, 99)) if rtt else None,
        'ik_max_ms': float(r.max()) if rtt else None,
    }


def round_trip_note(rt: dict, hosts: int) -> str:
    where = f'operator to compute host, {hosts} hosts'
    if not rt['ik_answered']:
        return f"IK round trips ({where}): none of {rt['ik_requests']} requests answered."
    return (
        f"IK round trips ({where}, {rt['ik_requests']} requests one at a time): median "
        f"{rt['ik_median_ms']:.2f} ms, p99 {rt['ik_p99_ms']:.2f} ms, "
        f"max {rt['ik_max_ms']:.2f} ms; "
        f"{rt['ik_answered']}/{rt['ik_requests']} answered."
    )
