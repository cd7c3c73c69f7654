"""ik_node in process: private context, the node plus a probe on one executor."""
import math
import time

import numpy as np
import pytest
from rclpy.parameter import Parameter
from snake_description import default_model, tip_position
from snake_description.paths import paper_circle
from snake_kinematics.ik_node import deeper, IkNode
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import ERROR, OK, status_level, status_values
from snake_msgs_bridge.geometry import array_to_point_stamped
from snake_msgs_bridge.joint_state import arrays_to_joint_state, joint_state_to_arrays
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.testing.probe import Probe

MODEL = default_model()


@pytest.fixture
def rig():
    probe = Probe('ik_probe')
    node = IkNode(context=probe.context)
    probe.add_node(node)
    sols, stats = [], []
    probe.node.create_subscription(topics.IK_SOLUTION.msg_class, topics.IK_SOLUTION.name,
                                   sols.append, deeper(topics.IK_SOLUTION.qos, 2000))
    probe.node.create_subscription(topics.IK_STATUS.msg_class, topics.IK_STATUS.name, stats.append,
                                   deeper(topics.IK_STATUS.qos, 2000))
    assert probe.wait_for_subscribers(topics.IK_REQUEST)
    assert probe.spin_until(lambda: probe.node.count_subscribers(topics.IK_SOLUTION.name) >= 1
                            and probe.node.count_publishers(topics.IK_STATUS.name) >= 1, 5.0)
    for attempt in range(20):   # graph-visible is not matched: warm up until an answer arrives
        request(probe, [0.19, 0.02, 0.13], 1 + attempt)
        if probe.spin_until(lambda: sols and stats, 0.5):
            break
    probe.spin_for(0.2)
    sols.clear()
    stats.clear()
    node._last_solution = None
    yield probe, node, sols, stats
    node.destroy_node()
    probe.close()


def request(probe, p, stamp, frame='base_link'):
    msg = array_to_point_stamped([0.0, 0.0, 0.0], stamp, frame)
    msg.point.x, msg.point.y, msg.point.z = (float(v) for v in p)
    probe.publish(topics.IK_REQUEST, msg)


def test_request_gets_named_solution_and_ok_status_with_its_stamp(rig):
    probe, node, sols, stats = rig
    p = np.array([0.19, 0.02, 0.13])
    request(probe, p, 1_000_000_123)
    assert probe.spin_until(lambda: sols and stats, 5.0)
    sol, st = sols[0], stats[0]
    assert time_to_ns(sol.header.stamp) == time_to_ns(st.header.stamp) == 1_000_000_123
    assert list(sol.name) == list(MODEL.joint_names)
    q = joint_state_to_arrays(sol, MODEL.joint_names).position
    assert np.linalg.norm(tip_position(MODEL, q) - p) <= 1e-12
    assert np.all(q >= MODEL.lower) and np.all(q <= MODEL.upper)
    assert status_level(st) == OK and len(st.status) == 1
    v = status_values(st)
    assert v['reason'] == 'ok' and float(v['error_m']) <= 1e-12 and float(v['solve_time_us']) > 0
    assert v['branch'] in ('1', '-1') and len(v['elbows'].split(',')) == 2
    assert math.isfinite(float(v['h'])) and v['method'] == 'geometric'


@pytest.mark.parametrize('point, frame, reason, words', [
    ([0.19, 0.02, 0.13], 'world', 'wrong_frame', "'world'"),
    ([0.19, 0.02, 0.13], '', 'wrong_frame', "''"),
    ([float('nan'), 0.02, 0.13], 'base_link', 'non_finite', 'NaN'),
    ([0.19, float('inf'), 0.13], 'base_link', 'non_finite', 'NaN'),
    ([1.0, 0.0, 0.1], 'base_link', 'out_of_reach', 'beyond the workspace'),
])
def test_bad_requests_get_one_error_status_and_no_solution(rig, point, frame, reason, words):
    probe, node, sols, stats = rig
    request(probe, point, 77, frame)
    request(probe, [0.19, 0.02, 0.13], 78)          # the node keeps serving
    assert probe.spin_until(lambda: len(stats) >= 2, 5.0)
    probe.spin_for(0.1)
    assert len(stats) == 2 and len(sols) == 1 and time_to_ns(sols[0].header.stamp) == 78
    bad = stats[0]
    assert time_to_ns(bad.header.stamp) == 77 and status_level(bad) == ERROR
    v = status_values(bad)
    assert v['reason'] == reason and words in bad.status[0].message
    assert 'distance_to_workspace_m' in v and 'solve_time_us' in v
    if reason == 'out_of_reach':
        # 1 m along x at the insertion height: the stretched chain reaches a2 + 4L
        expected = 1.0 - (float(MODEL.dh_a[1]) + 4 * float(MODEL.dh_a[2]))
        assert float(v['distance_to_workspace_m']) == pytest.approx(expected, abs=1e-12)
        assert len(v['nearest_point'].split(',')) == 3
    assert status_level(stats[1]) == OK


def test_seed_is_the_latest_joint_state(rig):
    probe, node, sols, stats = rig
    p = np.array([0.19, 0.02, 0.13])
    request(probe, p, 1)
    assert probe.spin_until(lambda: sols, 5.0)
    q_default = joint_state_to_arrays(sols[0], MODEL.joint_names).position
    # a live robot elsewhere in the family: the answer follows it
    from snake_kinematics import ik_family
    S = ik_family(MODEL, p, insertion=0.0).configurations(8)
    far = S.q[np.argmax(np.abs(S.q - q_default).sum(axis=1))]
    assert probe.wait_for_subscribers(topics.JOINT_STATES)
    probe.publish(topics.JOINT_STATES, arrays_to_joint_state(MODEL.joint_names, far, stamp_ns=5))
    probe.spin_for(0.5)   # delivered to ik_node's reader, which it reads at the next request
    request(probe, p, 2)
    assert probe.spin_until(lambda: len(sols) >= 2, 5.0)
    q = joint_state_to_arrays(sols[1], MODEL.joint_names).position
    np.testing.assert_allclose(q, far, atol=1e-7)


def test_parameters_held_insertion_and_validation(rig):
    probe, node, sols, stats = rig
    res = node.set_parameters([Parameter('insertion_mode', value='held'),
                               Parameter('insertion_value', value=0.0015)])
    assert all(r.successful for r in res)
    request(probe, [0.19, 0.02, 0.13], 9)
    assert probe.spin_until(lambda: sols, 5.0)
    assert joint_state_to_arrays(sols[0], MODEL.joint_names).position[0] == pytest.approx(0.0015)
    assert not node.set_parameters([Parameter('insertion_mode', value='sideways')])[0].successful
    assert not node.set_parameters([Parameter('weights', value=[1.0, 2.0])])[0].successful
    assert not node.set_parameters([Parameter('insertion_value', value=0.01)])[0].successful
    for name in ('insertion_mode', 'insertion_value', 'weights', 'seed', 'tolerance_m',
                 'queue_depth'):
        assert node.describe_parameter(name).description


def test_a_burst_of_1000_requests_is_answered_in_order(rig):
    probe, node, sols, stats = rig
    P = np.vstack([paper_circle(100)] * 10)
    P[::50] = [np.nan, 0, 0]                          # bad ones inside the burst
    for k, p in enumerate(P):
        request(probe, p, 1000 + k)
    assert probe.spin_until(lambda: len(stats) >= 1000, 60.0), len(stats)
    probe.spin_for(0.2)
    assert [time_to_ns(s.header.stamp) for s in stats] == [1000 + k for k in range(1000)]
    assert [status_level(s) for s in stats] == [ERROR if k % 50 == 0 else OK for k in range(1000)]
    assert len(sols) == 1000 - 20
    Q = np.array([joint_state_to_arrays(s, MODEL.joint_names).position for s in sols])
    good = np.array([k % 50 != 0 for k in range(1000)])
    assert np.abs(tip_position(MODEL, Q) - P[good]).max() <= 1e-12


def test_a_backlog_beyond_queue_depth_sheds_the_oldest_with_an_error_status():
    probe = Probe('ik_shed_probe')
    node = IkNode(context=probe.context, parameter_overrides=[Parameter('queue_depth', value=3)])
    probe.add_node(node)
    try:
        stats = []
        probe.node.create_subscription(topics.IK_STATUS.msg_class, topics.IK_STATUS.name,
                                       stats.append, deeper(topics.IK_STATUS.qos, 100))
        assert probe.wait_for_subscribers(topics.IK_REQUEST)
        for attempt in range(20):   # matched both ways before the burst
            request(probe, [0.19, 0.02, 0.13], 1 + attempt)
            if probe.spin_until(lambda: stats, 0.5):
                break
        probe.spin_for(0.2)
        stats.clear()
        C = paper_circle(10)
        for k, p in enumerate(C):    # queued before the node's next callback (delivery permitting)
            request(probe, p, 100 + k)
        time.sleep(0.5)
        assert probe.spin_until(lambda: len(stats) >= 10, 10.0), len(stats)
        probe.spin_for(0.2)
        assert [time_to_ns(s.header.stamp) for s in stats] == [100 + k for k in range(10)]
        # with all ten queued the first callback sheds the seven oldest; whatever arrived late
        # is answered: in any case shed ones first, in order, and at least three answered
        reasons = [status_values(s)['reason'] for s in stats]
        n_shed = reasons.count('shed')
        assert 1 <= n_shed <= 7 and reasons == ['shed'] * n_shed + ['ok'] * (10 - n_shed), reasons
        assert all(status_level(s) == ERROR for s in stats[:n_shed])
        assert 'queue_depth 3' in stats[0].status[0].message
    finally:
        node.destroy_node()
        probe.close()
