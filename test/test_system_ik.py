"""
ik_node as its own process on the session's private domain.

ik_node as its own process (install/snake_kinematics/lib/snake_kinematics/ik_node) on the session's
private domain: requests from a probe, every answer checked with FK, one status per request (bad
ones included), a clean SIGINT shutdown.
"""
import os
from pathlib import Path

import numpy as np
import pytest
from snake_description import default_model, tip_position
from snake_description.paths import paper_circle
from snake_kinematics.ik_node import deeper
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import ERROR, OK, status_level, status_values
from snake_msgs_bridge.geometry import array_to_point_stamped
from snake_msgs_bridge.joint_state import joint_state_to_arrays
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.testing.isolation import executable_path
from snake_msgs_bridge.testing.probe import Probe

pytestmark = pytest.mark.system

ROOT = Path(__file__).resolve().parent.parent
MODEL = default_model()


def test_executable_and_config_are_installed():
    path = executable_path('snake_kinematics', 'ik_node')
    assert path == ROOT / 'install' / 'snake_kinematics' / 'lib' / 'snake_kinematics' / 'ik_node'
    assert os.access(path, os.X_OK)
    share = ROOT / 'install' / 'snake_kinematics' / 'share' / 'snake_kinematics'
    assert (share / 'config' / 'ik_node.yaml').is_file()


def _point(p, stamp, frame='base_link'):
    msg = array_to_point_stamped([0.0, 0.0, 0.0], stamp, frame)
    msg.point.x, msg.point.y, msg.point.z = (float(v) for v in p)
    return msg


def test_ik_node_process_answers_every_request(start_node):
    config = (ROOT / 'install' / 'snake_kinematics' / 'share' / 'snake_kinematics' / 'config'
              / 'ik_node.yaml')
    proc = start_node('snake_kinematics', 'ik_node', params_file=str(config),
                      params={'seed_from_last_solution': True})
    with Probe('ik_system_probe') as probe:
        sols, stats = [], []
        probe.node.create_subscription(topics.IK_SOLUTION.msg_class, topics.IK_SOLUTION.name,
                                       sols.append, deeper(topics.IK_SOLUTION.qos, 2000))
        probe.node.create_subscription(topics.IK_STATUS.msg_class, topics.IK_STATUS.name,
                                       stats.append, deeper(topics.IK_STATUS.qos, 2000))
        assert probe.wait_for_subscribers(topics.IK_REQUEST, timeout=30.0), proc.output()
        assert probe.wait_for_publishers(topics.IK_STATUS, timeout=10.0)
        # a publisher in the graph is not yet matched with our reader: warm up until answered
        attempts = iter(range(1, 10 ** 6))
        assert probe.publish_until(topics.IK_REQUEST,
                                   lambda: _point([0.19, 0.02, 0.13], next(attempts)),
                                   lambda: stats and sols, timeout=20.0), proc.output()
        probe.spin_for(0.5)
        stats.clear()
        sols.clear()
        # the paper circle twice, with bad requests mixed in, published as one burst
        P = np.vstack([paper_circle(100)] * 2)
        frames = ['base_link'] * len(P)
        P[7] = [np.nan, 0.0, 0.1]
        frames[11] = 'world'
        P[13] = [1.0, 0.0, 0.1]
        for k, (p, f) in enumerate(zip(P, frames)):
            probe.publish(topics.IK_REQUEST, _point(p, 10_000 + k, f))
        assert probe.spin_until(lambda: len(stats) >= len(P), 30.0), (len(stats),
                                                                      proc.output()[-2000:])
        probe.spin_for(0.2)
        assert [time_to_ns(s.header.stamp) for s in stats] == [10_000 + k for k in range(len(P))]
        bad = {7: 'non_finite', 11: 'wrong_frame', 13: 'out_of_reach'}
        for k, s in enumerate(stats):
            v = status_values(s)
            if k in bad:
                assert status_level(s) == ERROR and v['reason'] == bad[k], (k, v)
            else:
                assert status_level(s) == OK and float(v['error_m']) <= 1e-12, (k, v)
        assert "'world'" in stats[11].status[0].message
        assert float(status_values(stats[13])['distance_to_workspace_m']) > 0.3
        good = [k for k in range(len(P)) if k not in bad]
        assert [time_to_ns(s.header.stamp) for s in sols] == [10_000 + k for k in good]
        Q = np.array([joint_state_to_arrays(s, MODEL.joint_names).position for s in sols])
        assert np.abs(tip_position(MODEL, Q) - P[good]).max() <= 1e-12
        assert np.all(Q >= MODEL.lower) and np.all(Q <= MODEL.upper)
        # seeded by the previous answer: no branch or elbow flip around the circle
        labels = {(status_values(stats[k])['branch'], status_values(stats[k])['elbows'])
                  for k in good}
        assert len(labels) == 1, labels
    assert proc.alive(), proc.output()
    assert proc.stop() == 0, proc.output()
