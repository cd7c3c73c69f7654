"""Teleoperation benchmark: command-to-setpoint latency of teleop_node at 100 Hz, Twist in on
/snake/teleop/cmd_vel -> first /snake/joint_command out (from rest), measured between the
probe's send time and the command's DDS receive stamp (both system clock). Ours reacts to a
command at once; the baseline is the same node on its fixed-rate timer only (MoveIt Servo
style, `react_immediately: false`). Also the teleop core's cost per control cycle. Prints
one table; never asserts.

    ./snake bench teleop [--samples 200]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from geometry_msgs.msg import Twist, Vector3
from snake_description import default_model
from snake_kinematics.geometric import solve
from snake_msgs_bridge import topics
from snake_msgs_bridge.isolation import NodeProcess, isolate_environment, lease_domain
from snake_msgs_bridge.joint_state import arrays_to_joint_state
from snake_msgs_bridge.machine import describe
from snake_msgs_bridge.probe import Probe
from snake_planner.teleop import TeleopConfig, TeleopCore

MODEL = default_model()
START_TIP = np.array([0.25, 0.03, 0.16])


def latencies(react: bool, samples: int, tmp: Path) -> np.ndarray:
    """Latency (ms) of `samples` commands, each sent with the teleop at rest."""
    q0 = solve(MODEL, START_TIP, seed=np.zeros(6), insertion=0.0).q
    proc = NodeProcess('snake_planner', 'teleop_node', tmp / f'teleop-{react}.log',
                       params={'react_immediately': react, 'command_timeout': 0.02})
    out = []
    try:
        with Probe('bench_teleop_probe') as probe:
            received = []
            probe.node.create_subscription(topics.JOINT_COMMAND.msg_class, topics.JOINT_COMMAND.name,
                                           lambda m, info: received.append(info['received_timestamp']),
                                           topics.JOINT_COMMAND.qos)
            assert probe.wait_for_subscribers(topics.TELEOP_CMD_VEL, timeout=30.0), proc.output()
            assert probe.wait_for_subscribers(topics.JOINT_STATES, timeout=30.0)
            probe.publish(topics.JOINT_STATES, arrays_to_joint_state(MODEL.joint_names, q0))
            probe.spin_for(0.5)
            twist = Twist(linear=Vector3(x=0.005))
            for k in range(samples):
                twist.linear.x = -twist.linear.x       # back and forth: stay inside the workspace
                before = len(received)
                sent = time.time_ns()
                probe.publish(topics.TELEOP_CMD_VEL, twist)
                if not probe.spin_until(lambda: len(received) > before, 5.0):
                    continue
                out.append((received[before] - sent) / 1e6)
                # at rest again: no command for 0.1 s
                last = [len(received)]

                def quiet():
                    if len(received) != last[0]:
                        last[0] = len(received)
                        quiet.since = time.monotonic()
                    return time.monotonic() - quiet.since > 0.1
                quiet.since = time.monotonic()
                probe.spin_until(quiet, 10.0)
    finally:
        proc.stop()
    return np.array(out)


def core_cycle_us(cycles: int = 2000) -> float:
    q0 = solve(MODEL, START_TIP, seed=np.zeros(6), insertion=0.0).q
    core = TeleopCore(MODEL, TeleopConfig.for_model(MODEL))
    core.set_joint_state(q0)
    t, start = 0, time.perf_counter()
    for k in range(cycles):
        t += 10_000_000
        core.command_velocity([0.005 if (k // 200) % 2 == 0 else -0.005, 0.0, 0.0], t)
        core.step(t)
    return (time.perf_counter() - start) / cycles * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--samples', type=int, default=200)
    args = parser.parse_args()
    lease = lease_domain()
    isolate_environment(lease.domain_id)
    with tempfile.TemporaryDirectory() as tmp:
        results = {react: latencies(react, args.samples, Path(tmp)) for react in (True, False)}
    cycle = core_cycle_us()
    print(f'machine: {describe()}')
    print('teleop_node at 100 Hz: Twist in -> /snake/joint_command out, from rest (ms), target p99 <= 5 ms')
    print(f'{"":>44} {"n":>5} {"median":>8} {"p99":>8} {"max":>8}')
    for react, label in ((True, 'ours (a cycle as soon as a command arrives)'),
                         (False, 'baseline (fixed-rate timer only)')):
        lat = results[react]
        print(f'{label:>44} {lat.size:>5} {np.median(lat):>8.3f} {np.percentile(lat, 99):>8.3f} {lat.max():>8.3f}')
    print(f'teleop core: {cycle:.0f} us per control cycle (IK + limits, no obstacles)')
    lease.release()


if __name__ == '__main__':
    main()
