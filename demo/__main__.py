"""./snake demo — starts the installed nodes on a private ROS domain and drives them.

Current scope: description_node in its own process, fed by a cycloidal joint-state
sweep; every tip it reports on /snake/tip is checked against forward kinematics.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
from snake_description import default_model, tip_position
from snake_msgs_bridge import topics
from snake_msgs_bridge.isolation import NodeProcess, isolate_environment, lease_domain
from snake_msgs_bridge.joint_state import arrays_to_joint_state
from snake_msgs_bridge.probe import Probe
from snake_msgs_bridge.stamps import time_to_ns


def cycloid(t: np.ndarray) -> np.ndarray:
    """Normalised cycloidal profile s(tau) on [0, 1] (ROBOT.md's corrected Eq. 21)."""
    return t - np.sin(2 * np.pi * t) / (2 * np.pi)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='./snake demo', description=__doc__.splitlines()[0])
    parser.add_argument('--out', type=Path, default=None, help='run folder (default: a new one under runs/)')
    parser.add_argument('--steps', type=int, default=20, help='joint states in the sweep')
    args = parser.parse_args(argv)

    if args.out is None:
        Path('runs').mkdir(exist_ok=True)
        out = Path(tempfile.mkdtemp(prefix='run-', dir='runs')).resolve()
    else:
        out = args.out.resolve()
        out.mkdir(parents=True, exist_ok=True)
    lease = lease_domain()
    isolate_environment(lease.domain_id)
    print(f'[demo] ROS_DOMAIN_ID={lease.domain_id}, localhost-only discovery; run folder {out}')

    model = default_model()
    q_goal = np.array([0.002, 0.6, 0.9, -0.5, -0.4, 0.3])
    node = NodeProcess('snake_description', 'description_node', out / 'description_node.log')
    try:
        with Probe('snake_demo') as probe:
            urdfs = probe.subscribe(topics.ROBOT_DESCRIPTION)
            tips = probe.subscribe(topics.TIP)
            if not probe.spin_until(lambda: urdfs, timeout=20.0):
                print('[demo] description_node did not publish /robot_description', file=sys.stderr)
                return 1
            print(f'[demo] description_node up: URDF of {len(urdfs[0].data)} bytes on /robot_description')
            probe.wait_for_subscribers(topics.JOINT_STATES)
            sent = {}
            for k, s in enumerate(cycloid(np.linspace(0.0, 1.0, args.steps))):
                q = s * q_goal
                stamp = (k + 1) * 10_000_000
                sent[stamp] = q
                probe.publish(topics.JOINT_STATES, arrays_to_joint_state(model.joint_names, q, stamp_ns=stamp))
                probe.spin_until(lambda: len(tips) >= len(sent), timeout=5.0)
            worst = 0.0
            for msg in tips:
                got = np.array([msg.point.x, msg.point.y, msg.point.z])
                q = sent[time_to_ns(msg.header.stamp)]
                worst = max(worst, float(np.abs(got - tip_position(model, q)).max()))
            last = tips[-1].point if tips else None
            print(f'[demo] {len(tips)}/{len(sent)} tips on /snake/tip; worst deviation from FK {worst:.2e} m')
            if last is not None:
                print(f'[demo] final tip (base_link): ({last.x:.4f}, {last.y:.4f}, {last.z:.4f}) m')
            if len(tips) != len(sent):
                return 1
    finally:
        code = node.stop()
        lease.release()
    print(f'[demo] description_node exited {code}; logs in {out}')
    return 0 if code == 0 else 1


if __name__ == '__main__':
    sys.exit(main())
