"""Dynamics benchmark: inverse dynamics per point (ours single and batched, pinocchio raw,
the reference Newton-Euler, the paper's 57 ms), a 100-point torque query over DDS, and the
/joint_states period jitter of robot_node at 100 and 500 Hz. Prints one table; never asserts.

    ./snake bench dynamics [--queries 200] [--seconds 10]
"""
from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
from builtin_interfaces.msg import Duration
from snake_description import default_model
from snake_dynamics.dynamics import Dynamics
from snake_dynamics.reference import newton_euler
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import status_values
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.testing.isolation import NodeProcess, isolate_environment, lease_domain
from snake_msgs_bridge.testing.machine import describe
from snake_msgs_bridge.testing.probe import Probe
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

PAPER_MS_PER_EVALUATION = 57.0  # the paper's Section 4 (MATLAB, Intel Core i3 2.4 GHz)


def per_call_us(fn, calls: int, repeats: int = 5) -> float:
    """Best of `repeats` of the mean time per call over `calls` calls (µs)."""
    best = float('inf')
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - start) / calls)
    return best * 1e6


def states(robot, count, seed=1):
    rng = np.random.default_rng(seed)
    q = rng.uniform(robot.lower, robot.upper, (count, robot.n_joints))
    qd = rng.uniform(-1, 1, (count, robot.n_joints)) * robot.velocity_limit
    qdd = rng.uniform(-1, 1, (count, robot.n_joints)) * robot.acceleration_limit
    return q, qd, qdd


def core_rows(robot) -> list[tuple[str, float, str]]:
    dyn, dyn_rotor = Dynamics(robot), Dynamics(robot, rotor_coupling=True)
    q, qd, qdd = states(robot, 1000)
    model, data = dyn.model, dyn.model.createData()
    pool = pin.ModelPool(model, 1)
    qT, qdT, qddT = (np.asfortranarray(a.T) for a in (q, qd, qdd))
    k = iter(range(10 ** 9))

    def single():
        i = next(k) % 1000
        dyn.rnea(q[i], qd[i], qdd[i])

    def single_rotor():
        i = next(k) % 1000
        dyn_rotor.rnea(q[i], qd[i], qdd[i])

    def raw():
        i = next(k) % 1000
        pin.rnea(model, data, q[i], qd[i], qdd[i])

    def reference():
        i = next(k) % 1000
        newton_euler(robot, q[i], qd[i], qdd[i])

    rows = [
        ('ours, single call Dynamics.rnea', per_call_us(single, 2000), '<= 20'),
        ('ours, single call, rotor coupling on', per_call_us(single_rotor, 500), ''),
    ]
    for n_points in (100, 1000):
        rows.append((f'ours, batch rnea_batch, {n_points}-point trajectory',
                     per_call_us(lambda: dyn.rnea_batch(q[:n_points], qd[:n_points], qdd[:n_points]),
                                 max(20, 20000 // n_points)) / n_points, '<= 5'))
    rows.append(('ours, batch, rotor coupling on, 100 points',
                 per_call_us(lambda: dyn_rotor.rnea_batch(q[:100], qd[:100], qdd[:100]), 100) / 100, ''))
    rows.append(('pinocchio raw pin.rnea, single call', per_call_us(raw, 5000), ''))
    rows.append(('pinocchio raw rneaInParallel(1 thread), 1000 points',
                 per_call_us(lambda: pin.rneaInParallel(1, pool, qT, qdT, qddT), 50) / 1000, ''))
    rows.append(('reference Newton-Euler (numpy, Eqs. 12-19)', per_call_us(reference, 200, 3), ''))
    rows.append(('paper (MATLAB, Core i3 2.4 GHz)', PAPER_MS_PER_EVALUATION * 1000, ''))
    return rows


def accuracy_rows(robot) -> list[tuple[str, float]]:
    """Largest differences (N, N*m) between pinocchio and the reference over 1000 random states."""
    from snake_dynamics.reference import newton_euler_batch
    q, qd, qdd = states(robot, 1000, seed=3)
    zero = np.zeros_like(q)
    armature = newton_euler_batch(robot, q, qd, qdd, rotor_coupling=False)
    full = newton_euler_batch(robot, q, qd, qdd)
    return [
        ('max abs(pinocchio - reference), armature only', np.abs(Dynamics(robot).rnea_batch(q, qd, qdd) - armature).max()),
        ('max abs(pinocchio + rotor coupling - reference)',
         np.abs(Dynamics(robot, rotor_coupling=True).rnea_batch(q, qd, qdd) - full).max()),
        ('max abs(gravity: pinocchio - reference)',
         np.abs(Dynamics(robot).rnea_batch(q, zero, zero)
                - newton_euler_batch(robot, q, zero, zero, rotor_coupling=False)).max()),
        ('size of the rotor coupling terms, max abs(tau)', np.abs(full - armature).max()),
        ('largest joint force in these states, max abs(tau)', np.abs(full).max()),
    ]


def torque_query_latency(robot, queries: int, log_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """For a 100-point trajectory: round trips (ms) publish request -> answer and status
    received, and the node's own compute times (ms, from the statuses)."""
    q, qd, qdd = states(robot, 100, seed=2)
    msg = JointTrajectory(joint_names=list(robot.joint_names))
    for i in range(100):
        msg.points.append(JointTrajectoryPoint(positions=q[i].tolist(), velocities=qd[i].tolist(),
                                               accelerations=qdd[i].tolist(),
                                               time_from_start=Duration(sec=0, nanosec=10_000_000 * (i + 1))))
    proc = NodeProcess('snake_dynamics', 'torque_node', log_dir / 'torque_node.log')
    out = []
    try:
        with Probe('bench_torque_probe') as probe:
            status = probe.subscribe(topics.DYNAMICS_STATUS)
            torques = probe.subscribe(topics.DYNAMICS_TORQUES)
            if not (probe.wait_for_subscribers(topics.DYNAMICS_REQUEST, timeout=30.0)
                    and probe.wait_for_publishers(topics.DYNAMICS_STATUS, timeout=30.0)):
                raise RuntimeError(f'torque_node did not come up:\n{proc.output()}')
            for k in range(queries + 10):
                msg.header.stamp.sec = k + 1
                start = time.perf_counter()
                probe.publish(topics.DYNAMICS_REQUEST, msg)
                if not probe.spin_until(lambda: len(status) > k and len(torques) > k, timeout=10.0):
                    raise RuntimeError('torque query timed out')
                if k >= 10:  # warm-up
                    out.append((time.perf_counter() - start) * 1e3)
            compute = [float(status_values(s)['compute_time_us']) * 1e-3 for s in status[10:]]
    finally:
        proc.stop()
    return np.array(out), np.array(compute)


def sleep_overshoot(seconds: float) -> np.ndarray:
    """Baseline for the jitter rows: periods (s) of a bare `time.sleep(1 ms)` loop, which
    shows how long this machine deschedules any process."""
    out, t, end = [], time.monotonic(), time.monotonic() + seconds
    while t < end:
        time.sleep(0.001)
        now = time.monotonic()
        out.append(now - t)
        t = now
    return np.array(out)


def joint_state_periods(seconds: float, log_dir: Path) -> dict[float, tuple[np.ndarray, np.ndarray]]:
    """robot_node at 100 and 500 Hz side by side: per rate, the stamp periods and the
    arrival periods at a subscriber in another process (s)."""
    rates = (100.0, 500.0)
    topic = {r: dataclasses.replace(topics.JOINT_STATES, name=f'/bench_{int(r)}/{topics.JOINT_STATES.name}')
             for r in rates}
    procs = [NodeProcess('snake_dynamics', 'robot_node', log_dir / f'robot_{int(r)}.log',
                         params={'publish_rate': r}, remaps={topics.JOINT_STATES.name: topic[r].name})
             for r in rates]
    try:
        with Probe('bench_rate_probe') as probe:
            boxes = {r: [] for r in rates}
            for r in rates:
                probe.node.create_subscription(topic[r].msg_class, topic[r].name,
                                               lambda m, box=boxes[r]: box.append((time.monotonic(), m)),
                                               topic[r].qos)
            if not probe.spin_until(lambda: all(boxes.values()), timeout=30.0):
                raise RuntimeError('robot_node did not publish')
            probe.spin_for(1.0)  # let start-up settle
            for box in boxes.values():
                box.clear()
            probe.spin_for(seconds)
            return {r: (np.diff([time_to_ns(m.header.stamp) for _, m in boxes[r]]) * 1e-9,
                        np.diff([t for t, _ in boxes[r]])) for r in rates}
    finally:
        for p in procs:
            p.stop()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='./snake bench dynamics', description=__doc__.splitlines()[0])
    parser.add_argument('--queries', type=int, default=200, help='torque queries over DDS')
    parser.add_argument('--seconds', type=float, default=10.0, help='/joint_states capture per rate')
    args = parser.parse_args(argv)
    lease = lease_domain()
    isolate_environment(lease.domain_id)
    robot = default_model()
    log_dir = Path(tempfile.mkdtemp(prefix='bench-dynamics-'))

    rows = core_rows(robot)
    accuracy = accuracy_rows(robot)
    latency, compute = torque_query_latency(robot, args.queries, log_dir)
    baseline = sleep_overshoot(min(args.seconds, 5.0))
    periods = joint_state_periods(args.seconds, log_dir)
    lease.release()

    print(f"machine: {describe(f'pinocchio {pin.__version__}')}")
    print()
    print(f'| {"inverse dynamics, per point":<56} | {"µs":>10} | {"target µs":>9} |')
    print(f'|{"-" * 58}|{"-" * 12}|{"-" * 11}|')
    for name, us, target in rows:
        print(f'| {name:<56} | {us:>10.2f} | {target:>9} |')
    print()
    print(f'| {"accuracy over 1000 random states":<56} | {"N, N·m":>10} |')
    print(f'|{"-" * 58}|{"-" * 12}|')
    for name, value in accuracy:
        print(f'| {name:<56} | {value:>10.2e} |')
    print()
    print(f'| {"over DDS / timing":<56} | {"value":>10} | {"target":>9} |')
    print(f'|{"-" * 58}|{"-" * 12}|{"-" * 11}|')
    print(f'| {f"torque query, 100 points, p50 ({len(latency)} queries)":<56} | '
          f'{np.percentile(latency, 50):>7.2f} ms | {"":>9} |')
    print(f'| {"torque query, 100 points, p99":<56} | {np.percentile(latency, 99):>7.2f} ms | {"<= 5 ms":>9} |')
    print(f'| {"torque query: node compute time (status) p50":<56} | {np.percentile(compute, 50):>7.2f} ms | {"":>9} |')
    print(f'| {"torque query: node compute time (status) p99":<56} | {np.percentile(compute, 99):>7.2f} ms | {"":>9} |')
    base_ms = (baseline - 0.001) * 1e3
    print(f'| {"baseline: bare sleep(1 ms) loop, overshoot p99":<56} | {np.percentile(base_ms, 99):>7.3f} ms | {"":>9} |')
    print(f'| {"baseline: bare sleep(1 ms) loop, overshoot max":<56} | {base_ms.max():>7.3f} ms | {"":>9} |')
    for rate, (stamp_dt, arrival_dt) in periods.items():
        stamp_error_ms = np.abs(stamp_dt - 1.0 / rate) * 1e3
        arrival_error_ms = np.abs(arrival_dt - 1.0 / rate) * 1e3
        measured = len(stamp_dt) / stamp_dt.sum()
        print(f'| {f"/joint_states {rate:g} Hz: rate from stamps over {stamp_dt.sum():.1f} s":<56} | '
              f'{measured:>7.2f} Hz | {"±2 %":>9} |')
        print(f'| {f"/joint_states {rate:g} Hz: stamp period error p99":<56} | '
              f'{np.percentile(stamp_error_ms, 99):>7.3f} ms | {"":>9} |')
        print(f'| {f"/joint_states {rate:g} Hz: arrival period error p99 (jitter)":<56} | '
              f'{np.percentile(arrival_error_ms, 99):>7.3f} ms | {"":>9} |')
        print(f'| {f"/joint_states {rate:g} Hz: arrival period error max":<56} | '
              f'{arrival_error_ms.max():>7.3f} ms | {"":>9} |')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
