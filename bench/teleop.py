"""
Teleoperation benchmark.

Prints tables; never asserts.

1. Worst tip speed / cap over the property scenarios (testkit/teleop_scenarios.py: random start
   poses incl. q = 0, near-stretched, next to limits and obstacles; random Twist / target /
   master + clutch sequences; FK of consecutive setpoints by pinocchio), ours against the
   previous core (git main's snake_planner/teleop.py before issue 12, on the same scenarios;
   it has no master mode, so those segments send it nothing). Target <= 1.01.
2. Time to reach the paper circle's centre (0.19, 0.02, 0.13) from q = 0 (grid time of the
   core, in process) against the straight-line lower bound distance / cap, and the deviation
   from that line, with no obstacles and in the default scene (the launch file's); the
   previous core beside it.
3. Command-to-setpoint latency of teleop_node (separate process): a Twist from rest (ours
   reacts at once, baseline `react_immediately: false`), and master mode at 500 Hz input
   (each master sample -> the first /snake/joint_command received after it; rate_hz 100
   and 500), between the probe's send time and the command's DDS receive stamp.

    ./snake bench teleop [--scenarios 300] [--samples 200]
"""
from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path
import subprocess
import sys
import tempfile
import time

from geometry_msgs.msg import PoseStamped, Twist, Vector3
import numpy as np
from snake_description import default_model
from snake_kinematics import solve
from snake_msgs_bridge import topics
from snake_msgs_bridge.joint_state import arrays_to_joint_state
from snake_msgs_bridge.testing.isolation import isolate_environment, lease_domain, NodeProcess
from snake_msgs_bridge.testing.machine import describe
from snake_msgs_bridge.testing.probe import Probe
from std_msgs.msg import Bool
from testkit.safety_oracle import SafetyChecker
from testkit.teleop_scenarios import run_scenario

ROOT = Path(__file__).resolve().parent.parent

MODEL = default_model()
START_TIP = np.array([0.25, 0.03, 0.16])
CENTRE = np.array([0.19, 0.02, 0.13])
KINDS = ('zero', 'stretched', 'limits', 'obstacles', 'random')
BASELINE_COMMIT = 'b54224f'   # main before issue 12


def baseline_module():
    """Load the previous teleop core from git as a module of snake_planner."""
    path = f'{BASELINE_COMMIT}:snake_planner/snake_planner/teleop.py'
    src = subprocess.run(['git', '-C', str(ROOT), 'show', path],
                         capture_output=True, text=True, check=True).stdout
    spec = importlib.util.spec_from_loader('snake_planner.teleop_baseline', loader=None)
    mod = importlib.util.module_from_spec(spec)
    mod.__package__ = 'snake_planner'
    sys.modules[spec.name] = mod
    exec(compile(src, 'teleop_baseline.py', 'exec'), mod.__dict__)
    return mod


class BaselineCore:
    """The previous core behind the new core's interface (step -> list, t_ns on steps)."""

    def __init__(self, mod, model, config):
        self.core = mod.TeleopCore(model, mod.TeleopConfig.for_model(model))

    def __getattr__(self, name):
        return getattr(self.core, name)

    def command_master(self, m, t_ns):
        pass

    def set_clutch(self, engaged, t_ns):
        pass

    def step(self, t_ns):
        s = self.core.step(t_ns)
        if s is None:
            return []
        out = type('Step', (), {})()
        out.q, out.qd, out.reason, out.t_ns = s.q, s.qd, s.reason, t_ns
        return [out]


def property_scenarios(n: int, core_factory=None):
    from testkit import teleop_scenarios
    checker = SafetyChecker(MODEL)
    original = teleop_scenarios.TeleopCore
    if core_factory is not None:
        teleop_scenarios.TeleopCore = core_factory
    worst, violations, setpoints = 0.0, 0, 0
    try:
        for i in range(n):
            rng = np.random.default_rng([20261216, i])
            out = run_scenario(rng, MODEL, checker, KINDS[i % len(KINDS)])
            worst = max(worst, out.worst_speed_ratio)
            violations += bool(out.violations)
            setpoints += out.setpoints
    finally:
        teleop_scenarios.TeleopCore = original
    return worst, violations, setpoints


def centre_from_q0(core):
    core.set_joint_state(np.zeros(6))
    core.command_target(CENTRE, 0)
    qs, t = [np.zeros(6)], 0
    for k in range(1, 4000):
        t = k * 10_000_000
        for s in core.step(t):
            qs.append(s.q)
        if core.idle:
            break
    checker = SafetyChecker(MODEL)
    tips = checker.frame_origins(np.array(qs))[:, -1]
    err = np.linalg.norm(tips - CENTRE, axis=1)
    reached = np.nonzero(err < 1e-3)[0]
    t_reach = reached[0] * 0.01 if reached.size else float('nan')
    u = (CENTRE - tips[0]) / np.linalg.norm(CENTRE - tips[0])
    d = tips - tips[0]
    dev = float(np.linalg.norm(d - np.outer(d @ u, u), axis=1).max())
    speed = float((np.linalg.norm(np.diff(tips, axis=0), axis=1) / 0.01).max())
    return t_reach, float(err[-1]), dev, speed


def subscribe_stamps(probe, received: list) -> None:
    """Append the DDS receive stamp (ns, system clock) of every /snake/joint_command."""
    t = topics.JOINT_COMMAND
    probe.node.create_subscription(
        t.msg_class, t.name, lambda m, info: received.append(info['received_timestamp']), t.qos)


def twist_latencies(react: bool, samples: int, tmp: Path) -> np.ndarray:
    """Latency (ms) of `samples` Twist commands, each sent with the teleop at rest."""
    q0 = solve(MODEL, START_TIP, seed=np.zeros(6), insertion=0.0).q
    proc = NodeProcess('snake_planner', 'teleop_node', tmp / f'teleop-{react}.log',
                       params={'react_immediately': react, 'command_timeout': 0.02})
    out = []
    try:
        with Probe('bench_teleop_probe') as probe:
            received = []
            subscribe_stamps(probe, received)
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


def master_latencies(rate_hz: float, seconds: float, tmp: Path) -> np.ndarray:
    """
    Measure master-mode latency at 500 Hz input.

    Master mode, 500 Hz samples of a moving master: latency (ms) from each sample to the first
    /snake/joint_command received after it.
    """
    q0 = solve(MODEL, START_TIP, seed=np.zeros(6), insertion=0.0).q
    proc = NodeProcess('snake_planner', 'teleop_node', tmp / f'teleop-master-{rate_hz}.log',
                       params={'rate_hz': float(rate_hz)})
    sent, received = [], []
    try:
        with Probe('bench_teleop_master') as probe:
            subscribe_stamps(probe, received)
            assert probe.wait_for_subscribers(topics.TELEOP_MASTER, timeout=30.0), proc.output()
            assert probe.wait_for_subscribers(topics.JOINT_STATES, timeout=30.0)
            probe.publish(topics.JOINT_STATES, arrays_to_joint_state(MODEL.joint_names, q0))
            probe.spin_for(0.5)
            probe.publish(topics.TELEOP_CLUTCH, Bool(data=True))
            probe.spin_for(0.2)
            msg = PoseStamped()
            msg.header.frame_id = topics.BASE_FRAME
            msg.pose.orientation.w = 1.0
            t0 = time.monotonic()

            def tick():
                tau = time.monotonic() - t0
                msg.pose.position.x = 0.02 * np.sin(2.0 * tau)     # 4 mm of tip at scale 0.2
                sent.append(time.time_ns())
                probe.publish(topics.TELEOP_MASTER, msg)
            timer = probe.node.create_timer(0.002, tick)
            probe.spin_for(seconds)
            probe.node.destroy_timer(timer)
            probe.spin_for(0.3)
    finally:
        proc.stop()
    rec = np.array(received)
    out = []
    for s in sent[50:]:                     # skip the start (the first motion from rest)
        k = np.searchsorted(rec, s)
        if k < rec.size:
            out.append((rec[k] - s) / 1e6)
    return np.array(out)


def row(label, lat):
    return (f'{label:>46} {lat.size:>5} {np.median(lat):>8.3f} {np.percentile(lat, 99):>8.3f} '
            f'{lat.max():>8.3f}')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--scenarios', type=int, default=300)
    parser.add_argument('--samples', type=int, default=200)
    args = parser.parse_args()
    base = baseline_module()
    print(f'machine: {describe()}')
    from snake_planner.teleop import TeleopConfig, TeleopCore
    ours = property_scenarios(args.scenarios)
    theirs = property_scenarios(args.scenarios,
                                lambda model, config: BaselineCore(base, model, config))
    print(f'property scenarios ({args.scenarios}, testkit/teleop_scenarios.py): worst tip speed / '
          'cap, '
          'target <= 1.01')
    print(f'{"":>22} {"worst/cap":>10} {"scenarios failing the oracle":>30} {"setpoints":>10}')
    for label, (w, v, n) in (('ours', ours), ('previous core', theirs)):
        print(f'{label:>22} {w:>10.4f} {v:>30} {n:>10}')
    dist = float(np.linalg.norm(CENTRE - np.array([0.32, 0.0, 0.1])))
    print(f'\ncircle centre from q = 0: distance {dist * 1e3:.1f} mm, lower bound distance / cap '
          '= '
          f'{dist / 0.02:.3f} s (target: < bound + 2 s)')
    print(f'{"":>22} {"reached (s)":>12} {"final err (mm)":>15} {"line dev (mm)":>14} '
          f'{"max speed/cap":>14}')
    ours_c = centre_from_q0(TeleopCore(MODEL, TeleopConfig.for_model(MODEL)))
    theirs_c = centre_from_q0(BaselineCore(base, MODEL, None))
    from snake_planner.obstacles import load_scene, scene_dir
    scene = load_scene(scene_dir() / 'default.yaml')
    ours_s = TeleopCore(MODEL, TeleopConfig.for_model(MODEL))
    ours_s.set_obstacles(scene)
    theirs_s = BaselineCore(base, MODEL, None)
    theirs_s.set_obstacles(scene)
    rows = (('ours', ours_c), ('previous core', theirs_c),
            ('ours, default scene', centre_from_q0(ours_s)),
            ('previous, default scene', centre_from_q0(theirs_s)))
    for label, (t, e, d, v) in rows:
        print(f'{label:>22} {t:>12.3f} {e * 1e3:>15.3f} {d * 1e3:>14.3f} {v / 0.02:>14.3f}')
    lease = lease_domain()
    isolate_environment(lease.domain_id)
    with tempfile.TemporaryDirectory() as tmp:
        tw = {react: twist_latencies(react, args.samples, Path(tmp)) for react in (True, False)}
        ms = {rate: master_latencies(rate, 3.0, Path(tmp)) for rate in (100.0, 500.0)}
    print('\nteleop_node command -> /snake/joint_command latency (ms)')
    print(f'{"":>46} {"n":>5} {"median":>8} {"p99":>8} {"max":>8}')
    print(row('Twist from rest, ours (starts at once)', tw[True]))
    print(row('Twist from rest, baseline (timer only)', tw[False]))
    print(row('master 500 Hz in, rate_hz 100', ms[100.0]))
    print(row('master 500 Hz in, rate_hz 500', ms[500.0]))
    lease.release()


if __name__ == '__main__':
    main()
