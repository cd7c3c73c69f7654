"""
Floods, short version (the 60 s version is bench/flood.py).

Ik_node at 1000 requests/s and torque_node at 200 requests/s, each as its own process. Every
request is answered in order (or explicitly shed with a status); none is silently lost; resident
memory grows by less than 20 MB. Rates and latencies are printed, never asserted (a loaded
machine).
"""
from flood_driver import flood
import numpy as np
import pytest
from snake_description import default_model
from snake_description.paths import paper_circle
from snake_msgs_bridge import topics
from snake_msgs_bridge.geometry import array_to_point_stamped
from snake_msgs_bridge.probe import Probe
from snake_msgs_bridge.trajectory import arrays_to_joint_trajectory

pytestmark = pytest.mark.system
MODEL = default_model()
CIRCLE = np.asarray(paper_circle(100))
DURATION = 2.0


def ik_request(i, stamp_ns):
    return array_to_point_stamped(CIRCLE[i % len(CIRCLE)], stamp_ns, topics.BASE_FRAME)


def torque_request(i, stamp_ns):
    q = np.tile(np.linspace(-0.5, 0.5, 6) * ((i % 7) / 7.0), (5, 1))
    q[:, 0] = 0.001
    return arrays_to_joint_trajectory(MODEL.joint_names, 0.01 * np.arange(5), q, np.full((5, 6),
                                                                                         0.3),
                                      np.full((5, 6), -1.0), stamp_ns=stamp_ns)


@pytest.mark.parametrize('package, executable, request_topic, status_topic, make, rate', [
    ('snake_kinematics', 'ik_node', topics.IK_REQUEST, topics.IK_STATUS, ik_request, 1000.0),
    ('snake_dynamics', 'torque_node', topics.DYNAMICS_REQUEST, topics.DYNAMICS_STATUS,
     torque_request, 200.0),
], ids=['ik_1000_per_s', 'torque_200_per_s'])
def test_flood_is_answered_in_order_without_loss(start_node, package, executable, request_topic,
                                                 status_topic, make, rate):
    proc = start_node(package, executable)
    with Probe('flood_probe') as probe:
        r = flood(probe, request_topic, status_topic, make, rate, DURATION, pid=proc.pid)
    print(f'{executable}: sent {r.sent} at {r.send_rate_hz:.0f}/s, answered {r.answered} '
          f'({r.errors} ERROR), shed {r.shed}, lost {r.lost}, out of order {r.out_of_order}, '
          f'latency p50 {r.latency_ms(50):.1f} ms p99 {r.latency_ms(99):.1f} ms, RSS growth '
          f'{r.rss_growth_mib:.2f} MiB')
    assert proc.alive(), proc.output()[-2000:]
    assert r.sent == int(rate * DURATION)
    assert r.lost == 0 and r.duplicates == 0 and r.out_of_order == 0
    assert r.answered + r.shed == r.sent and r.errors == 0
    assert r.rss_growth_mib < 20.0
