"""
Fuzzing the query nodes in process.

ik_node (/snake/ik/request, /joint_states) and torque_node (/snake/dynamics/request), >= 500
(--full-counts: 2000) hypothesis-generated messages per subscription, in bursts.

Every query gets exactly one status, in order, carrying the query's stamp; every query our
own oracle calls bad gets ERROR; every OK answer is correct (IK: pinocchio FK of the
solution hits the target inside the limits; torques: finite, one row per point); and after
each burst a good query gets the same answer as before any fuzzing.
"""
import math
import os

from fuzz_messages import joint_states, joint_trajectories, NodeHarness, point_stampeds
from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from snake_description import default_model
from snake_dynamics.torque_node import TorqueNode
from snake_kinematics.ik_node import IkNode
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import ERROR, OK, status_level
from snake_msgs_bridge.geometry import array_to_point_stamped
from snake_msgs_bridge.joint_state import joint_state_to_arrays
from snake_msgs_bridge.trajectory import arrays_to_joint_trajectory, joint_trajectory_to_arrays
from testkit.safety_oracle import SafetyChecker

MODEL = default_model()
NAMES = MODEL.joint_names
CHECKER = SafetyChecker(MODEL)
FULL_COUNTS = os.environ.get('SNAKE_FULL_COUNTS') == '1'   # ./snake bench full_counts
TOTAL = 2000 if FULL_COUNTS else 500


def bursts(strategy, size):
    """Run the decorated function on TOTAL / size hypothesis bursts of `size` messages."""
    def wrap(fn):
        return settings(max_examples=-(-TOTAL // size), deadline=None, database=None,
                        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])(
            given(st.lists(strategy, min_size=size, max_size=size))(fn))
    return wrap


def same_stamp(a, b) -> bool:
    return a.sec == b.sec and a.nanosec == b.nanosec


def ask(h, topic, messages, answers, count):
    """Send `messages`; spin until `count` more answers arrived; return those answers."""
    start = len(answers)
    assert h.send_all(topic, messages)
    assert h.probe.spin_until(lambda: len(answers) >= start + count, 30.0), \
        f'{len(answers) - start} answers to {count} queries on {topic.name}'
    # an extra answer would arrive before the next query's and fail its stamp check
    return answers[start:]


# ----------------------------------------------------------------- ik_node

GOOD_Q = np.array([0.0, 0.3, 0.4, -0.3, 0.5, 0.2])
GOOD_TARGET = CHECKER.frame_origins(GOOD_Q)[0, -1]


@pytest.fixture
def ik():
    h = NodeHarness(IkNode, 'fuzz_ik_probe')
    h.statuses = h.probe.subscribe(topics.IK_STATUS)
    h.solutions = h.probe.subscribe(topics.IK_SOLUTION)
    assert h.probe.wait_for_subscribers(topics.IK_REQUEST)
    assert (h.probe.wait_for_publishers(topics.IK_STATUS)
            and h.probe.wait_for_publishers(topics.IK_SOLUTION))
    yield h
    h.close()


def good_ik(h, stamp_ns):
    status = ask(h, topics.IK_REQUEST,
                 [array_to_point_stamped(GOOD_TARGET, stamp_ns, 'base_link')], h.statuses, 1)
    assert len(status) == 1 and status_level(status[0]) == OK, status
    assert h.probe.spin_until(lambda: h.solutions
                              and h.solutions[-1].header.stamp.sec == stamp_ns // 10 ** 9
                              and h.solutions[-1].header.stamp.nanosec == stamp_ns % 10 ** 9, 10.0)
    return joint_state_to_arrays(h.solutions[-1], NAMES).position


def ik_bad(msg) -> bool:
    p = msg.point
    return msg.header.frame_id != 'base_link' or not all(math.isfinite(v) for v in (p.x, p.y, p.z))


def test_ik_node_answers_fuzzed_requests_one_status_each(ik):
    h = ik
    reference = good_ik(h, 1)
    sent = []

    @bursts(point_stampeds(), 50)
    def burst(messages):
        n_solutions = len(h.solutions)
        got = ask(h, topics.IK_REQUEST, messages, h.statuses, len(messages))
        assert len(got) == len(messages), 'not exactly one status per request'
        ok = []
        for msg, status in zip(messages, got):
            assert same_stamp(status.header.stamp, msg.header.stamp)
            if ik_bad(msg):
                assert status_level(status) == ERROR, (msg, status)
            elif status_level(status) == OK:
                ok.append(msg)
        assert h.probe.spin_until(lambda: len(h.solutions) >= n_solutions + len(ok), 10.0)
        solutions = h.solutions[n_solutions:]
        assert len(solutions) == len(ok), 'a solution without an OK status (or the reverse)'
        for msg, sol in zip(ok, solutions):
            assert same_stamp(sol.header.stamp, msg.header.stamp)
            q = joint_state_to_arrays(sol, NAMES).position
            assert MODEL.within_limits(q, tol=1e-9)
            np.testing.assert_allclose(CHECKER.frame_origins(q)[0, -1],
                                       [msg.point.x, msg.point.y, msg.point.z], atol=1e-6)
        sent.extend(messages)
        np.testing.assert_array_equal(good_ik(h, 2 + len(sent)), reference)

    burst()
    assert (len(sent) >= TOTAL
            and h.received[topics.IK_REQUEST.name] == len(sent) + 1 + len(sent) // 50)
    assert sum(map(ik_bad, sent)) > len(sent) // 4


def test_ik_node_survives_fuzzed_joint_states_as_seeds(ik):
    h = ik
    sent = []

    @bursts(joint_states(NAMES, -3.0, 3.0), 10)
    def burst(messages):
        assert h.send_all(topics.JOINT_STATES, messages)
        sent.extend(messages)
        q = good_ik(h, 1 + len(sent))    # whatever seed the burst left, the answer is exact
        np.testing.assert_allclose(CHECKER.frame_origins(q)[0, -1], GOOD_TARGET, atol=1e-9)
        assert MODEL.within_limits(q, tol=1e-9)

    burst()
    assert len(sent) >= TOTAL and h.received[topics.JOINT_STATES.name] == len(sent)


# ----------------------------------------------------------------- torque_node

@pytest.fixture
def torque():
    h = NodeHarness(TorqueNode, 'fuzz_torque_probe')
    h.statuses = h.probe.subscribe(topics.DYNAMICS_STATUS)
    h.torques = h.probe.subscribe(topics.DYNAMICS_TORQUES)
    assert h.probe.wait_for_subscribers(topics.DYNAMICS_REQUEST)
    assert (h.probe.wait_for_publishers(topics.DYNAMICS_STATUS)
            and h.probe.wait_for_publishers(topics.DYNAMICS_TORQUES))
    yield h
    h.close()


def good_request(stamp_ns):
    t = np.array([0.0, 0.1, 0.2])
    q = np.tile(GOOD_Q, (3, 1))
    return arrays_to_joint_trajectory(NAMES, t, q, np.full((3, 6), 0.2), np.full((3, 6), -0.5),
                                      stamp_ns=stamp_ns)


def good_torques(h, stamp_ns):
    n = len(h.torques)
    status = ask(h, topics.DYNAMICS_REQUEST, [good_request(stamp_ns)], h.statuses, 1)
    assert len(status) == 1 and status_level(status[0]) == OK, status
    assert h.probe.spin_until(lambda: len(h.torques) > n, 10.0)
    return joint_trajectory_to_arrays(h.torques[-1], NAMES, require=('positions', 'effort')).effort


def torque_bad(msg) -> bool:
    """Our oracle: a request the node must refuse (names, lengths, NaN/inf, times, limits)."""
    names = list(msg.joint_names)
    if sorted(names) != sorted(NAMES) or not msg.points:
        return True
    times = [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in msg.points]
    if times[0] < 0 or any(b <= a for a, b in zip(times, times[1:])):
        return True
    for field in ('positions', 'velocities', 'accelerations'):
        lengths = {len(getattr(p, field)) for p in msg.points}
        if field == 'positions' and lengths != {6}:
            return True
        if lengths not in ({0}, {6}):
            return True
        if any(not math.isfinite(v) for p in msg.points for v in getattr(p, field)):
            return True
    q = np.array([[p.positions[names.index(n)] for n in NAMES] for p in msg.points])
    return not np.all(MODEL.within_limits(q, tol=1e-12))


@st.composite
def in_limit_trajectories(draw):
    """Request the node must answer: positions inside the limits, any finite rates (some huge)."""
    k = draw(st.integers(1, 4))
    q = np.array([[draw(st.floats(lo, hi)) for lo, hi in zip(MODEL.lower, MODEL.upper)]
                  for _ in range(k)])
    rates = st.one_of(st.floats(-50.0, 50.0),
                      st.sampled_from((0.0, 1e6, -1e6, 1e20, 1e150, 5e-324)))
    qd, qdd = (np.array([[draw(rates) for _ in NAMES] for _ in range(k)]) for _ in range(2))
    stamp = draw(st.integers(0, 2 ** 31 * 10 ** 9 - 1))
    return arrays_to_joint_trajectory(NAMES, 0.01 * np.arange(k), q, qd, qdd, stamp_ns=stamp)


def test_torque_node_answers_fuzzed_requests_one_status_each(torque):
    h = torque
    reference = good_torques(h, 1)
    sent = []

    @bursts(st.one_of(joint_trajectories(NAMES, -0.5, 0.5, max_points=4), in_limit_trajectories()),
            10)
    def burst(messages):
        n_torques = len(h.torques)
        got = ask(h, topics.DYNAMICS_REQUEST, messages, h.statuses, len(messages))
        assert len(got) == len(messages), 'not exactly one status per request'
        ok = []
        for msg, status in zip(messages, got):
            assert same_stamp(status.header.stamp, msg.header.stamp)
            if torque_bad(msg):
                assert status_level(status) == ERROR, (msg, status)
            if status_level(status) == OK:
                ok.append(msg)
        assert h.probe.spin_until(lambda: len(h.torques) >= n_torques + len(ok), 10.0)
        answers = h.torques[n_torques:]
        assert len(answers) == len(ok), 'torques without an OK status (or the reverse)'
        for msg, answer in zip(ok, answers):
            assert same_stamp(answer.header.stamp, msg.header.stamp)
            effort = joint_trajectory_to_arrays(
                answer, NAMES, require=('positions', 'effort')).effort
            assert effort.shape == (len(msg.points), 6) and np.all(np.isfinite(effort))
        sent.extend(messages)
        np.testing.assert_array_equal(good_torques(h, 2 + len(sent)), reference)

    burst()
    assert (len(sent) >= TOTAL
            and h.received[topics.DYNAMICS_REQUEST.name] == len(sent) + 1 + len(sent) // 10)
    assert sum(map(torque_bad, sent)) > len(sent) // 4
    assert sum(
        not torque_bad(m) for m in sent) > len(sent) // 4, 'the fuzz must also send valid queries'
