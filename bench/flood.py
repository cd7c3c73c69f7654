"""Floods, long version: ik_node at 1000 requests/s and torque_node at 200 requests/s for
60 s each (each node its own process, on a private ROS domain with localhost discovery).
Prints what was sent, answered, shed, lost and reordered, latencies and the growth of the
node's resident memory, plus the machine. Never asserts.

    ./snake bench flood [--duration 60] [--ik-rate 1000] [--torque-rate 200]
"""
from __future__ import annotations

import argparse
from pathlib import Path
import tempfile

from snake_msgs_bridge.testing.isolation import isolate_environment, lease_domain, NodeProcess
from snake_msgs_bridge.testing.machine import describe


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=60.0)
    ap.add_argument('--ik-rate', type=float, default=1000.0)
    ap.add_argument('--torque-rate', type=float, default=200.0)
    args = ap.parse_args()
    lease = lease_domain()
    isolate_environment(lease.domain_id)
    # imported after the environment is set: rclpy reads it at init
    from snake_msgs_bridge import topics
    from snake_msgs_bridge.testing.probe import Probe
    from testkit.flood import flood, ik_request, torque_request

    runs = [('snake_kinematics', 'ik_node', topics.IK_REQUEST, topics.IK_STATUS, ik_request, args.ik_rate),
            ('snake_dynamics', 'torque_node', topics.DYNAMICS_REQUEST, topics.DYNAMICS_STATUS, torque_request,
             args.torque_rate)]
    rows = []
    with tempfile.TemporaryDirectory() as logs:
        for package, exe, req, status, make, rate in runs:
            proc = NodeProcess(package, exe, Path(logs) / f'{exe}.log')
            try:
                with Probe('flood_bench') as probe:
                    r = flood(probe, req, status, make, rate, args.duration, pid=proc.pid)
                alive = proc.alive()
            finally:
                code = proc.stop()
            rows.append((exe, r, alive, code))
    lease.release()

    print(f'\nFlood benchmark, {args.duration:g} s per node (ROS_DOMAIN_ID={lease.domain_id}, localhost only)')
    print(f'machine: {describe()}\n')
    head = ('node', 'asked/s', 'sent/s', 'sent', 'answered', 'ERROR', 'shed', 'lost', 'reordered',
            'p50 ms', 'p95 ms', 'p99 ms', 'max ms', 'RSS MiB', 'growth MiB', 'exit')
    print(' | '.join(head))
    print(' | '.join('---' for _ in head))
    for exe, r, alive, code in rows:
        rss0 = r.rss_kib[0] / 1024 if r.rss_kib else float('nan')
        print(' | '.join(str(v) for v in (
            exe, f'{r.rate_hz:g}', f'{r.send_rate_hz:.0f}', r.sent, r.answered, r.errors, r.shed, r.lost,
            r.out_of_order, f'{r.latency_ms(50):.1f}', f'{r.latency_ms(95):.1f}', f'{r.latency_ms(99):.1f}',
            f'{r.latency_ms(100):.1f}', f'{rss0:.1f}', f'{r.rss_growth_mib:.2f}',
            code if not alive else f'{code} (ran to the end)')))


if __name__ == '__main__':
    main()
