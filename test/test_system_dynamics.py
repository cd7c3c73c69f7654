"""torque_node and robot_node as their own processes, on the session's private domain."""
import dataclasses

from builtin_interfaces.msg import Duration
import numpy as np
import pytest
from snake_description import default_model
from snake_dynamics.reference import newton_euler
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import ERROR, OK, status_level, status_values
from snake_msgs_bridge.joint_state import arrays_to_joint_state
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.testing.probe import Probe
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

pytestmark = pytest.mark.system


def _config(node):
    """Return the installed parameter file of a node (share/snake_dynamics/config/<node>.yaml)."""
    from ament_index_python.packages import get_package_share_directory
    return f'{get_package_share_directory("snake_dynamics")}/config/{node}.yaml'


ROBOT = default_model()
NAMES = list(ROBOT.joint_names)
N = ROBOT.n_joints


def _request(q, stamp_sec):
    msg = JointTrajectory(joint_names=NAMES[::-1])
    msg.header.stamp.sec = stamp_sec
    for i, qi in enumerate(q):
        msg.points.append(JointTrajectoryPoint(positions=[float(v) for v in qi[::-1]],
                                               time_from_start=Duration(sec=i + 1)))
    return msg


def answered(probe, status, torques, proc):
    """
    Have one request answered, then forget it.

    torque_node's writers have then matched our readers: in the graph they can be listed
    before, and answers sent then are lost to us (seen in a full run: both answers to a bad
    and a good request never came).
    """
    assert probe.publish_until(topics.DYNAMICS_REQUEST,
                               lambda: _request(np.zeros((2, N)), stamp_sec=100),
                               lambda: status and torques, timeout=20.0), proc.output()
    status.clear()
    torques.clear()


def stamps(msgs):
    """Return the whole seconds of the header stamps: a late warm-up answer is told apart."""
    return {m.header.stamp.sec for m in msgs}


def test_torque_node_process_answers_rejects_and_keeps_serving(start_node):
    proc = start_node('snake_dynamics', 'torque_node', params_file=_config('torque_node'))
    with Probe('torque_system_probe') as probe:
        torques = probe.subscribe(topics.DYNAMICS_TORQUES)
        status = probe.subscribe(topics.DYNAMICS_STATUS)
        assert probe.wait_for_subscribers(topics.DYNAMICS_REQUEST, timeout=20.0), proc.output()
        assert probe.wait_for_publishers(topics.DYNAMICS_STATUS, timeout=20.0)
        assert probe.wait_for_publishers(topics.DYNAMICS_TORQUES, timeout=20.0)
        answered(probe, status, torques, proc)
        bad = _request(np.zeros((2, N)), stamp_sec=1)
        bad.points[1].positions[0] = float('inf')
        probe.publish(topics.DYNAMICS_REQUEST, bad)
        q = np.array([[0.001, 0.5, 0.2, -0.1, 0.3, 0.0], [0.0, -1.0, 0.4, 0.4, -0.2, 0.1]])
        probe.publish(topics.DYNAMICS_REQUEST, _request(q, stamp_sec=2))
        assert probe.spin_until(lambda: stamps(status) >= {1, 2} and 2 in stamps(torques),
                                timeout=20.0), proc.output()
        by_stamp = {time_to_ns(s.header.stamp): s for s in status}
        assert (status_level(by_stamp[10 ** 9]) == ERROR
                and status_values(by_stamp[10 ** 9])['reason'] == 'non_finite')
        assert status_level(by_stamp[2 * 10 ** 9]) == OK
        answer = next(t for t in torques if t.header.stamp.sec == 2)
        effort = np.array([p.effort for p in answer.points])[:, ::-1]
        zero = np.zeros(N)
        np.testing.assert_allclose(effort, [newton_euler(ROBOT, qi, zero, zero) for qi in q],
                                   atol=1e-12)
    assert proc.alive()
    assert proc.stop() == 0, proc.output()


def test_torque_node_process_takes_a_set_of_states_with_all_times_zero(start_node):
    """
    A batch of states with every time_from_start 0 is answered point by point.

    A batch of states (every time_from_start 0, the natural way to ask for torques at many poses)
    is answered point by point; equal times are fine, only a time that goes back is an error
    ('decreasing_time'). Torques from the independent Newton-Euler reference.
    """
    proc = start_node('snake_dynamics', 'torque_node')
    rng = np.random.default_rng(7)
    q = rng.uniform(ROBOT.lower, ROBOT.upper, (12, N))
    q[0] = 0.0                                           # q = 0 among them
    qd = rng.uniform(-1, 1, (12, N)) * ROBOT.velocity_limit
    states = _request(q, stamp_sec=3)
    for point, v in zip(states.points, qd):
        point.time_from_start = Duration()
        point.velocities = [float(x) for x in v[::-1]]
    repeated = _request(q[:3], stamp_sec=4)
    repeated.points[2].time_from_start = repeated.points[1].time_from_start
    back = _request(q[:3], stamp_sec=5)
    back.points[2].time_from_start = Duration(sec=0, nanosec=500_000_000)
    with Probe('torque_states_probe') as probe:
        torques = probe.subscribe(topics.DYNAMICS_TORQUES)
        status = probe.subscribe(topics.DYNAMICS_STATUS)
        assert probe.wait_for_subscribers(topics.DYNAMICS_REQUEST, timeout=20.0), proc.output()
        assert probe.wait_for_publishers(topics.DYNAMICS_STATUS, timeout=20.0)
        assert probe.wait_for_publishers(topics.DYNAMICS_TORQUES, timeout=20.0)
        answered(probe, status, torques, proc)
        for msg in (states, repeated, back):
            probe.publish(topics.DYNAMICS_REQUEST, msg)
        assert probe.spin_until(lambda: stamps(status) >= {3, 4, 5}
                                and stamps(torques) >= {3, 4}, timeout=20.0), proc.output()
        by_stamp = {time_to_ns(s.header.stamp): status_values(s) for s in status}
        assert by_stamp[3 * 10 ** 9]['reason'] == 'ok' and by_stamp[3 * 10 ** 9]['points'] == '12'
        assert by_stamp[4 * 10 ** 9]['reason'] == 'ok'
        assert by_stamp[5 * 10 ** 9]['reason'] == 'decreasing_time'
        answer = next(t for t in torques if time_to_ns(t.header.stamp) == 3 * 10 ** 9)
        assert all((p.time_from_start.sec, p.time_from_start.nanosec) == (0, 0)
                   for p in answer.points)
        effort = np.array([p.effort for p in answer.points])[:, ::-1]
        zero = np.zeros(N)
        reference = [newton_euler(ROBOT, qi, vi, zero) for qi, vi in zip(q, qd)]
        np.testing.assert_allclose(effort, reference, atol=1e-9)
    assert proc.stop() == 0, proc.output()


def _states_topic(prefix):
    return dataclasses.replace(topics.JOINT_STATES, name=f'/{prefix}/{topics.JOINT_STATES.name}')


def test_robot_node_rates_over_10_s_from_stamps(start_node):
    """
    100 Hz and 500 Hz robots side by side for 10 s of stamps.

    The published rate (messages received per second of stamps) within 2 %, stamps strictly
    increasing and never more than one period apart except where a message was lost. The benchmark
    reports the arrival jitter.
    """
    rates = {'rate_100': 100.0, 'rate_500': 500.0}
    procs = {p: start_node('snake_dynamics', 'robot_node', params={'publish_rate': r},
                           remaps={topics.JOINT_STATES.name: _states_topic(p).name})
             for p, r in rates.items()}
    with Probe('robot_rate_probe') as probe:
        # deep histories: the published rate is measured, not what a loaded probe kept up with
        boxes = {p: probe.subscribe(_states_topic(p), depth=5000) for p in rates}

        def span(box):
            return ((time_to_ns(box[-1].header.stamp) - time_to_ns(box[0].header.stamp)) * 1e-9
                    if box else 0.0)

        assert probe.spin_until(
            lambda: all(boxes.values()), timeout=30.0), [p.output() for p in procs.values()]
        for box in boxes.values():
            box.clear()
        assert probe.spin_until(lambda: all(span(b) >= 10.0 for b in boxes.values()), timeout=60.0)
        for prefix, nominal in rates.items():
            box = boxes[prefix]
            stamps = np.array([time_to_ns(m.header.stamp) for m in box])
            measured = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) * 1e-9)
            assert abs(measured - nominal) <= 0.02 * nominal, (prefix, measured)
            steps = np.diff(stamps)
            period_ns = round(1e9 / nominal)
            assert np.all(steps > 0) and np.all(steps % period_ns == 0), (prefix, np.unique(steps))
            assert np.mean(steps == period_ns) >= 0.98, (prefix,
                                                         np.unique(steps, return_counts=True))
    for proc in procs.values():
        assert proc.stop() == 0, proc.output()


def test_robot_node_process_follows_a_command_and_holds(start_node):
    proc = start_node('snake_dynamics', 'robot_node', params_file=_config('robot_node'))
    target = np.array([0.001, 0.6, -0.3, 0.2, 0.1, -0.2])
    with Probe('robot_system_probe') as probe:
        states = probe.subscribe(topics.JOINT_STATES)
        assert probe.wait_for_subscribers(topics.JOINT_COMMAND, timeout=20.0), proc.output()
        probe.publish(topics.JOINT_COMMAND, arrays_to_joint_state(NAMES, target, stamp_ns=3))
        assert probe.spin_until(lambda: states and np.array_equal(states[-1].position, target),
                                timeout=20.0)
        count = len(states)
        assert probe.spin_until(lambda: len(states) >= count + 20, timeout=20.0)
        assert all(np.array_equal(m.position, target) and not np.any(m.velocity)
                   for m in states[count:])
    assert proc.stop() == 0, proc.output()
