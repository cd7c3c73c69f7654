"""
What a reader of /joint_states costs, reliable (the topic's profile) against best effort.

    ./snake bench joint_state_readers [--readers 4] [--rounds 3] [--window 10]

robot_node (its executable from install/, publishing at 100 Hz) and, in this process,
`--readers` nodes each holding an OnDemandSubscription of /joint_states (never read: what
ik_node and planner_node hold), either with the topic's reliable profile or with
a best-effort copy of it. Per round and variant, the CPU over a `--window` s window
(/proc utime+stime of robot_node, process time of the readers), % of one core; the
variants alternate, with robot_node restarted for each, and a round with no reader gives
robot_node's own cost. Prints, never asserts; see docs/streaming.md, "Idle cost" (the
nodes keep the reliable profile).
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import tempfile
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from snake_msgs_bridge import topics
from snake_msgs_bridge.on_demand import OnDemandSubscription
from snake_msgs_bridge.testing.isolation import isolate_environment, lease_domain, NodeProcess

TICK = os.sysconf('SC_CLK_TCK')
VARIANTS = ('no reader', 'reliable', 'best effort')


def best_effort(qos: QoSProfile) -> QoSProfile:
    """Return a best-effort copy of `qos` (it matches the topic's reliable writer)."""
    return QoSProfile(depth=int(qos.depth), history=qos.history,
                      reliability=ReliabilityPolicy.BEST_EFFORT, durability=qos.durability)


def cpu_ticks(pid: int) -> int:
    """Return utime + stime (clock ticks) of process `pid`."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return int(fields[11]) + int(fields[12])


def measure(variant: str, readers: int, window: float, context, log: Path
            ) -> tuple[float, float]:
    """Return (% robot_node, % readers) over `window` s for one variant."""
    robot = NodeProcess('snake_dynamics', 'robot_node', log)
    nodes = []
    try:
        count = 0 if variant == 'no reader' else readers
        qos = best_effort(topics.JOINT_STATES.qos) if variant == 'best effort' else None
        for i in range(count):
            node = Node(f'reader_{i}', context=context)
            nodes.append(node)
            OnDemandSubscription(node, topics.JOINT_STATES, qos=qos)
        time.sleep(5.0)   # discovery and matching done, the states flowing
        robot0, own0, t0 = cpu_ticks(robot.proc.pid), time.process_time(), time.monotonic()
        time.sleep(window)
        dt = time.monotonic() - t0
        return (100.0 * (cpu_ticks(robot.proc.pid) - robot0) / TICK / dt,
                100.0 * (time.process_time() - own0) / dt)
    finally:
        for node in nodes:
            node.destroy_node()
        robot.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--readers', type=int, default=4)
    parser.add_argument('--rounds', type=int, default=3)
    parser.add_argument('--window', type=float, default=10.0)
    args = parser.parse_args()
    lease = lease_domain()
    isolate_environment(lease.domain_id)
    context = rclpy.Context()
    rclpy.init(context=context)
    rows = {v: [] for v in VARIANTS}
    log = Path(tempfile.mkdtemp(prefix='joint_state_readers_')) / 'robot_node.log'
    try:
        for _ in range(args.rounds):
            for variant in VARIANTS:
                rows[variant].append(measure(variant, args.readers, args.window, context, log))
    finally:
        rclpy.shutdown(context=context)
        lease.release()
    print(f'{args.readers} on-demand readers of /joint_states (100 Hz, robot_node), '
          f'{args.window:g} s windows, {args.rounds} rounds, variants alternating; '
          '% of one core, one figure per round')
    print()
    print('| readers | robot_node | the readers | total |')
    print('|---|---|---|---|')
    for variant, got in rows.items():
        cells = [' / '.join(f'{r[k]:.1f}' for r in got) for k in (0, 1)]
        total = ' / '.join(f'{a + b:.1f}' for a, b in got)
        print(f'| {variant} | {cells[0]} | {cells[1]} | {total} |')


if __name__ == '__main__':
    main()
