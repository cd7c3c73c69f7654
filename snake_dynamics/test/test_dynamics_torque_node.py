"""torque_node in process: answers, statuses, bad requests, the tip wrench parameter, shedding."""
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from rclpy.parameter import Parameter
from snake_description import default_model
from snake_dynamics.reference import newton_euler
from snake_dynamics.torque_node import TorqueNode
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import ERROR, OK, status_level, status_values
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.testing.probe import Probe
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

ROBOT = default_model()
NAMES = list(ROBOT.joint_names)
N = ROBOT.n_joints
ORDER = [2, 5, 0, 3, 1, 4]  # the request's joint order (deliberately not the model's)


@pytest.fixture
def probe_and_node():
    probe = Probe('torque_probe')
    node = TorqueNode(context=probe.context)
    probe.add_node(node)
    yield probe, node
    node.destroy_node()
    probe.close()


def _request(q, qd=None, qdd=None, stamp_sec=1, names=None):
    """A request built by hand, joints in ORDER."""
    msg = JointTrajectory(joint_names=names if names is not None else [NAMES[k] for k in ORDER])
    msg.header.stamp.sec = stamp_sec
    msg.header.frame_id = 'base_link'
    for i in range(len(q)):
        p = JointTrajectoryPoint(positions=[float(v) for v in np.asarray(q[i])[ORDER]],
                                 time_from_start=Duration(sec=0, nanosec=10_000_000 * (i + 1)))
        if qd is not None:
            p.velocities = [float(v) for v in np.asarray(qd[i])[ORDER]]
        if qdd is not None:
            p.accelerations = [float(v) for v in np.asarray(qdd[i])[ORDER]]
        msg.points.append(p)
    return msg


def _states(rng, count):
    q = rng.uniform(ROBOT.lower, ROBOT.upper, (count, N))
    qd = rng.uniform(-1, 1, (count, N)) * ROBOT.velocity_limit
    qdd = rng.uniform(-1, 1, (count, N)) * ROBOT.acceleration_limit
    return q, qd, qdd


def _ask(probe, msg):
    torques, status = probe.received.setdefault(topics.DYNAMICS_TORQUES.name, []), \
        probe.received.setdefault(topics.DYNAMICS_STATUS.name, [])
    n_status = len(status)
    probe.publish(topics.DYNAMICS_REQUEST, msg)
    assert probe.spin_until(lambda: len(status) > n_status, timeout=10.0)
    return status[-1], torques


@pytest.fixture
def ready(probe_and_node):
    probe, node = probe_and_node
    probe.subscribe(topics.DYNAMICS_TORQUES)
    probe.subscribe(topics.DYNAMICS_STATUS)
    assert probe.wait_for_subscribers(topics.DYNAMICS_REQUEST)
    return probe, node


def test_answers_with_efforts_in_the_request_order(ready):
    probe, _ = ready
    q, qd, qdd = _states(np.random.default_rng(41), 20)
    status, torques = _ask(probe, _request(q, qd, qdd, stamp_sec=42))
    assert status_level(status) == OK and time_to_ns(status.header.stamp) == 42_000_000_000
    values = status_values(status)
    assert values['reason'] == 'ok' and values['points'] == '20' and float(values['compute_time_us']) > 0
    assert probe.spin_until(lambda: torques, timeout=10.0)
    answer = torques[-1]
    assert time_to_ns(answer.header.stamp) == 42_000_000_000 and answer.joint_names == [NAMES[k] for k in ORDER]
    expected = np.array([newton_euler(ROBOT, q[i], qd[i], qdd[i]) for i in range(20)])[:, ORDER]
    effort = np.array([p.effort for p in answer.points])
    np.testing.assert_allclose(effort, expected, rtol=0, atol=1e-9)
    np.testing.assert_array_equal([p.positions for p in answer.points], q[:, ORDER])
    assert [p.time_from_start.nanosec for p in answer.points] == [10_000_000 * (i + 1) for i in range(20)]


def test_empty_velocities_and_accelerations_mean_zero(ready):
    probe, _ = ready
    q, _, _ = _states(np.random.default_rng(42), 5)
    status, torques = _ask(probe, _request(q))
    assert status_level(status) == OK
    assert probe.spin_until(lambda: torques, timeout=10.0)
    effort = np.array([p.effort for p in torques[-1].points])
    zero = np.zeros(N)
    np.testing.assert_allclose(effort, np.array([newton_euler(ROBOT, qk, zero, zero) for qk in q])[:, ORDER],
                               atol=1e-12)
    assert all(len(p.velocities) == 0 for p in torques[-1].points)


def _bad_requests():
    rng = np.random.default_rng(43)
    q, qd, qdd = _states(rng, 3)
    partial = _request(q, qd, qdd)
    partial.points[1].velocities = []
    nan = _request(q, qd, qdd)
    nan.points[2].accelerations[1] = float('nan')
    outside = q.copy()
    outside[1, 3] = 3.0
    backwards = _request(q)
    backwards.points[2].time_from_start = Duration(sec=0, nanosec=5_000_000)
    return [
        (partial, 'length_mismatch'),
        (nan, 'non_finite'),
        (_request(outside), 'outside_limits'),
        (backwards, 'decreasing_time'),
        (_request(q, names=[NAMES[k] for k in ORDER[:5]] + ['elbow']), 'unknown_joint'),
        (JointTrajectory(joint_names=NAMES), 'empty_trajectory'),
    ]


def test_bad_requests_get_error_statuses_and_the_node_keeps_serving(ready):
    probe, _ = ready
    torques = probe.received[topics.DYNAMICS_TORQUES.name]
    for k, (msg, reason) in enumerate(_bad_requests()):
        msg.header.stamp.sec = 100 + k
        status, _ = _ask(probe, msg)
        assert status_level(status) == ERROR, reason
        assert status_values(status)['reason'] == reason and time_to_ns(status.header.stamp) == (100 + k) * 10 ** 9
    q, _, _ = _states(np.random.default_rng(44), 2)
    status, _ = _ask(probe, _request(q, stamp_sec=7))
    assert status_level(status) == OK
    assert probe.spin_until(lambda: torques, timeout=10.0)
    assert len(torques) == 1 and time_to_ns(torques[0].header.stamp) == 7 * 10 ** 9


def test_tip_wrench_parameter_applies_to_later_queries(ready):
    probe, node = ready
    wrench = [0.0, 0.0, 0.5, 0.0, 0.01, 0.0]
    assert node.set_parameters([Parameter('tip_wrench', value=wrench)])[0].successful
    assert not node.set_parameters([Parameter('tip_wrench', value=[1.0, 2.0])])[0].successful
    q, qd, qdd = _states(np.random.default_rng(45), 4)
    status, torques = _ask(probe, _request(q, qd, qdd))
    assert status_level(status) == OK and probe.spin_until(lambda: torques, timeout=10.0)
    effort = np.array([p.effort for p in torques[-1].points])
    expected = np.array([newton_euler(ROBOT, q[i], qd[i], qdd[i], tip_wrench=wrench) for i in range(4)])
    np.testing.assert_allclose(effort, expected[:, ORDER], atol=1e-9)


def test_gravity_parameter():
    probe = Probe('torque_probe_gravity')
    node = TorqueNode(context=probe.context, parameter_overrides=[Parameter('gravity_world', value=[0.0, 0.0, 0.0])])
    probe.add_node(node)
    try:
        probe.subscribe(topics.DYNAMICS_TORQUES), probe.subscribe(topics.DYNAMICS_STATUS)
        assert probe.wait_for_subscribers(topics.DYNAMICS_REQUEST)
        q, _, _ = _states(np.random.default_rng(46), 3)
        status, torques = _ask(probe, _request(q))
        assert status_level(status) == OK and probe.spin_until(lambda: torques, timeout=10.0)
        assert np.abs([p.effort for p in torques[-1].points]).max() < 1e-15  # weightless and still
    finally:
        node.destroy_node()
        probe.close()


def test_a_backlog_beyond_queue_depth_sheds_the_oldest_with_an_error_status():
    probe = Probe('torque_shed_probe')
    node = TorqueNode(context=probe.context, parameter_overrides=[Parameter('queue_depth', value=3)])
    probe.add_node(node)
    try:
        torques, stats = probe.subscribe(topics.DYNAMICS_TORQUES), probe.subscribe(topics.DYNAMICS_STATUS)
        assert probe.wait_for_subscribers(topics.DYNAMICS_REQUEST)
        q, qd, qdd = _states(np.random.default_rng(47), 2)
        for attempt in range(20):   # matched both ways before the burst
            probe.publish(topics.DYNAMICS_REQUEST, _request(q, qd, qdd, stamp_sec=1 + attempt))
            if probe.spin_until(lambda: stats and torques, 0.5):
                break
        probe.spin_for(0.2)
        stats.clear(), torques.clear()
        for k in range(10):          # queued before the node's next callback (delivery permitting)
            probe.publish(topics.DYNAMICS_REQUEST, _request(q, qd, qdd, stamp_sec=100 + k))
        time.sleep(0.5)
        assert probe.spin_until(lambda: len(stats) >= 10, 10.0), len(stats)
        probe.spin_for(0.2)
        assert [time_to_ns(s.header.stamp) for s in stats] == [(100 + k) * 10 ** 9 for k in range(10)]
        # with all ten queued the first callback sheds the seven oldest; whatever arrived late
        # is answered: in any case shed ones first, in order, and at least three answered
        reasons = [status_values(s)['reason'] for s in stats]
        n_shed = reasons.count('shed')
        assert 1 <= n_shed <= 7 and reasons == ['shed'] * n_shed + ['ok'] * (10 - n_shed), reasons
        assert all(status_level(s) == ERROR and status_values(s)['points'] == '2' for s in stats[:n_shed])
        assert 'queue_depth 3' in stats[0].status[0].message
        # only the answered ones get torques, with their own stamps
        assert [time_to_ns(t.header.stamp) for t in torques] == [(100 + k) * 10 ** 9 for k in range(n_shed, 10)]
        assert node.describe_parameter('queue_depth').description
    finally:
        node.destroy_node()
        probe.close()
