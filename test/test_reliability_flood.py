"""Floods, short version (the 60 s version is bench/flood.py): ik_node at 1000 requests/s
and torque_node at 200 requests/s, each as its own process. Every request is answered in
order (or explicitly shed with a status); none is silently lost; resident memory grows by
less than 20 MB. Rates and latencies are printed, never asserted (a loaded machine)."""
import pytest
from snake_msgs_bridge import topics
from snake_msgs_bridge.testing.probe import Probe
from testkit.flood import flood, ik_request, torque_request

pytestmark = pytest.mark.system
DURATION = 2.0


@pytest.mark.parametrize('package, executable, request_topic, status_topic, make, rate', [
    ('snake_kinematics', 'ik_node', topics.IK_REQUEST, topics.IK_STATUS, ik_request, 1000.0),
    ('snake_dynamics', 'torque_node', topics.DYNAMICS_REQUEST, topics.DYNAMICS_STATUS, torque_request, 200.0),
], ids=['ik_1000_per_s', 'torque_200_per_s'])
def test_flood_is_answered_in_order_without_loss(start_node, package, executable, request_topic, status_topic,
                                                 make, rate):
    proc = start_node(package, executable)
    with Probe('flood_probe') as probe:
        r = flood(probe, request_topic, status_topic, make, rate, DURATION, pid=proc.pid)
    print(f'{executable}: sent {r.sent} at {r.send_rate_hz:.0f}/s, answered {r.answered} ({r.errors} ERROR), '
          f'shed {r.shed}, lost {r.lost}, out of order {r.out_of_order}, latency p50 {r.latency_ms(50):.1f} ms '
          f'p99 {r.latency_ms(99):.1f} ms, RSS growth {r.rss_growth_mib:.2f} MiB')
    assert proc.alive(), proc.output()[-2000:]
    assert r.sent == int(rate * DURATION)
    assert r.lost == 0 and r.duplicates == 0 and r.out_of_order == 0
    assert r.answered + r.shed == r.sent and r.errors == 0
    assert r.rss_growth_mib < 20.0
