"""
Fuzzing the nodes that move the robot, in process.

Robot_node (/snake/joint_command), obstacle_node (/snake/obstacles/update), planner_node
(/snake/plan/request, /joint_states, /snake/obstacles) and teleop_node (/snake/teleop/cmd_vel,
/snake/teleop/target, /joint_states, /snake/obstacles): >= 2000 hypothesis-generated messages per
subscription with --full-counts (./snake bench full_counts); in ./snake test, 500 for
obstacle_node, planner_node's inputs and teleop_node (the slowest) and 1000 for robot_node.

Besides "no crash, one status per query, ERROR for what our oracle calls bad, the next good
query served", the outputs that move the robot are checked by the independent safety
checker: whatever the fuzz sends, robot_node's /joint_states, every planned trajectory and
planner_node's /snake/joint_command stream keep position, velocity and acceleration limits
(finite differences of the samples); teleop_node's commands stay inside the position
limits. Two defects the checker found (planner commands jumping after a motion ends while
the robot lags; trajectory times colliding at nanosecond rounding) are fixed in
snake_planner; their tests at the end stay as regressions.
"""
import math
import os
import threading
import time

from fuzz_messages import (canonical, joint_states, marker_arrays, NodeHarness, point_stampeds,
                           pose_arrays, twists)
from geometry_msgs.msg import Pose, PoseArray
from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from snake_description import default_model
from snake_dynamics.robot_node import RobotNode
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import ERROR, OK, status_level, status_values, WARN
from snake_msgs_bridge.geometry import array_to_point_stamped
from snake_msgs_bridge.joint_state import arrays_to_joint_state, joint_state_to_arrays
from snake_msgs_bridge.markers import marker_array_to_specs
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.testing.stamp_seconds import stamp_seconds
from snake_msgs_bridge.trajectory import joint_trajectory_to_arrays
from snake_planner.obstacle_markers import obstacles_from_specs
from snake_planner.obstacle_node import ObstacleNode
from snake_planner.planner_node import PlannerNode
from snake_planner.teleop_node import TeleopNode
from testkit.safety_oracle import SafetyChecker, solids_from_markers
from visualization_msgs.msg import Marker, MarkerArray

MODEL = default_model()
NAMES = MODEL.joint_names
CHECKER = SafetyChecker(MODEL)
FULL_COUNTS = os.environ.get('SNAKE_FULL_COUNTS') == '1'   # ./snake bench full_counts
TOTAL = 2000
LIGHT_TOTAL = TOTAL if FULL_COUNTS else 500   # the three slowest tests in ./snake test
ROBOT_TOTAL = TOTAL   # robot_node's commands (1000 in the suite once gave 14 clamped ones)
GOOD_Q = np.array([0.0, 0.3, 0.4, -0.3, 0.5, 0.2])
GOOD_TIP = CHECKER.frame_origins(GOOD_Q)[0, -1]


def bursts(strategy, size, total=TOTAL):
    """Run the decorated function on total / size hypothesis bursts of `size` messages."""
    def wrap(fn):
        return settings(max_examples=-(-total // size), deadline=None, database=None,
                        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])(
            given(st.lists(strategy, min_size=size, max_size=size))(fn))
    return wrap


def same_stamp(a, b) -> bool:
    return a.sec == b.sec and a.nanosec == b.nanosec


def finite(values) -> bool:
    return all(math.isfinite(v) for v in values)


def command_kind(msg) -> str:
    """Our oracle for a /snake/joint_command: 'bad', 'clamped' or 'ok'."""
    n = len(NAMES)
    if not canonical(msg.header.stamp) or sorted(
            msg.name) != sorted(NAMES) or len(set(msg.name)) != n:
        return 'bad'
    if len(msg.position) != n or not finite(msg.position):
        return 'bad'
    if any(len(f) not in (0, n) or not finite(f) for f in (msg.velocity, msg.effort)):
        return 'bad'
    q = np.array([msg.position[list(msg.name).index(j)] for j in NAMES])
    return 'ok' if MODEL.within_limits(q) else 'clamped'


def stream_arrays(messages):
    """Return (times (K,) s, positions (K, n)) of stamped JointStates, in arrival order."""
    t = stamp_seconds(messages)
    return t, np.array([joint_state_to_arrays(m, NAMES).position for m in messages])


def test_a_stream_after_a_long_pause_starts_from_the_nearest_fresh_start():
    """
    assert_safe_stream after a 0.9 s pause: two fresh starts are within reach, only one is near.

    The stream rests at qa, then (a motion from /joint_states) starts from qb, 1e-5 rad away;
    another fresh start 2.4 rad away is also within a_max dt^2 / 2. Checked from the far one,
    the step to the next setpoint is a 2.7 rad/s jump; from qb the stream is safe.
    """
    qa = np.array([0.0, -2.4525, 0.27, -0.59, -0.30, -0.59])
    qb = qa + 1e-5
    far = qa.copy()
    far[1] += 2.4
    stamps = [0.0, 0.01, 0.02, 0.92, 0.93]
    positions = [qa, qa, qa, qb, qb + 1e-5]
    velocities = [np.zeros(6)] * 3 + [np.full(6, 1e-3)] * 2
    msgs = [arrays_to_joint_state(NAMES, q, v, stamp_ns=int(t * 1e9) + 1_000_000_000)
            for t, q, v in zip(stamps, positions, velocities)]
    assert_safe_stream(msgs, np.array([far, qb]))


def test_a_stream_that_goes_on_from_its_own_rest_after_a_pause_is_one_stream():
    """
    assert_safe_stream after a 0.53 s pause: the stream goes on from where it rested.

    A fresh start 1.1 rad away is within a_max dt^2 / 2 of the next setpoint (1.4 rad), but
    so is the rest itself, 1e-7 rad away: checked from the far start, the stream's step is a
    2.08 rad/s jump (seen in a fresh clone's phase 1); as one stream it is safe.
    """
    qa = np.array([0.0, 7e-6, -0.595711, -1.093495, -0.899403, -1.093495])
    stamps = [0.0, 0.01, 0.02, 0.546, 0.556, 0.566]
    positions = [qa, qa, qa, qa + 1e-7, qa + 2e-6, qa + 8e-6]
    velocities = [np.zeros(6)] * 3 + [np.full(6, 1e-4), np.full(6, 2e-4), np.full(6, 6e-4)]
    msgs = [arrays_to_joint_state(NAMES, q, v, stamp_ns=int(t * 1e9) + 1_000_000_000)
            for t, q, v in zip(stamps, positions, velocities)]
    assert assert_safe_stream(msgs, np.zeros((1, 6))) == 0


def planned(statuses) -> list:
    """Return the plan answers (OK 'ok' or 'replanned'): one trajectory each, in order."""
    return [s for s in statuses
            if status_level(s) == OK and status_values(s)['reason'] in ('ok', 'replanned')]


def fresh_starts(h) -> np.ndarray:
    """
    First positions (k, n) of the motions planner_node started from the robot's state.

    A request after our motion ended starts from /joint_states (status value start
    'joint_states') when the robot rests farther than resume_tolerance from our last setpoint,
    or after stale states (the last setpoint is forgotten): here when robot_node, a thread of
    this loaded process, fell behind. The command stream then steps from our last setpoint to
    where the robot rests, which is no step for the robot. Trajectories and plan answers are
    published in the same order.
    """
    starts = [joint_trajectory_to_arrays(traj, NAMES).positions[0]
              for traj, plan in zip(h.trajectories, planned(h.statuses))
              if status_values(plan).get('start') == 'joint_states']
    return np.array(starts).reshape(-1, len(NAMES))


def assert_safe_stream(messages, starts=np.empty((0, len(NAMES)))):
    """
    Check the command stream with the independent checker, one unbroken stream at a time.

    A new stream begins at setpoint i only after one at rest (i - 1: zero velocity), only
    where a motion from rest at setpoint i - 1 cannot have reached it, and only where a motion
    from rest at one of `starts` (fresh_starts), begun after setpoint i - 1, can have: within
    a_max dt^2 / 2 of that start on every joint, dt the time between the two setpoints (the
    nearest such start). That stream is checked from the start, put at rest at setpoint
    i - 1's time (the motion began no earlier); all else is checked as one stream.
    """
    t, Q = stream_arrays(messages)
    begins = [(0, None)]   # (setpoint a stream begins at, the rest position it begins from)
    for i in range(1, len(t)):
        reach = 0.5 * MODEL.acceleration_limit * (t[i] - t[i - 1]) ** 2 + 1e-12
        near = np.all(np.abs(starts - Q[i]) <= reach, axis=1)
        # the previous stream at rest (its motion ended or its stop did), the next from rest,
        # from the nearest start that can have reached it (after a long pause the reach is
        # wide: a gap of 0.88 s admitted starts 3.9 rad away, and the first of them made a
        # continuous stream look like a 2.8 rad/s jump)
        # (and a stream that goes on from its own rest is one stream: after a pause of
        # 0.53 s a start 1.1 rad away was within reach of a setpoint 1e-7 rad from the rest,
        # and checked from there the stream's next step was a 2.08 rad/s jump)
        goes_on = np.all(np.abs(Q[i] - Q[i - 1]) <= reach)
        if np.any(near) and not goes_on and not np.any(messages[i - 1].velocity):
            gap = np.where(near, np.max(np.abs(starts - Q[i]), axis=1), np.inf)
            begins.append((i, starts[np.argmin(gap)]))
    violations = []
    for (a, q0), (b, _) in zip(begins, begins[1:] + [(len(t), None)]):
        ts, Qs, offset = t[a:b], Q[a:b], a
        if q0 is not None:   # from rest at q0, at the previous setpoint's time
            ts, Qs, offset = np.r_[t[a - 1], ts], np.vstack([q0, Qs]), a - 1
        violations += [(kind, offset + j, *rest)
                       for kind, j, *rest in CHECKER.check(ts, Qs).violations]
    if violations:
        i = max(violations[0][1], 0)
        k = slice(max(i - 3, 0), i + 4)
        raise AssertionError(
            f'{violations[:5]} (streams from setpoints {[a for a, _ in begins]}); around '
            f'setpoint {i} of {len(t)}: stamps (ns) '
            f'{[time_to_ns(m.header.stamp) for m in messages[k]]}, positions '
            f'{np.round(Q[k], 6).tolist()}, velocities '
            f'{[np.round(m.velocity, 6).tolist() for m in messages[k]]}')
    return len(begins) - 1


# ----------------------------------------------------------------- robot_node

def test_robot_node_keeps_its_limits_under_fuzzed_commands():
    h = NodeHarness(RobotNode, 'fuzz_robot_probe')
    try:
        statuses = h.probe.subscribe(topics.ROBOT_STATUS)
        states = []
        h.probe.node.create_subscription(topics.JOINT_STATES.msg_class, topics.JOINT_STATES.name,
                                         states.append,
                                         QoSProfile(
                                             depth=1000,
                                             reliability=topics.JOINT_STATES.qos.reliability))
        assert h.probe.wait_for_subscribers(
            topics.JOINT_COMMAND) and h.probe.wait_for_publishers(
            topics.ROBOT_STATUS)
        sent = []

        @bursts(joint_states(NAMES, -3.5, 3.5), 10, ROBOT_TOTAL)
        def burst(messages):
            start = len(statuses)
            expected = [(m.header.stamp, {'bad': ERROR, 'clamped': WARN}[k])
                        for m, k in ((m, command_kind(m)) for m in messages) if k != 'ok']
            assert h.send_all(topics.JOINT_COMMAND, messages)
            assert h.probe.spin_until(lambda: len(statuses) >= start + len(expected), 10.0)
            got = statuses[start:]
            assert len(got) == len(expected), 'a command without its status, or a status too many'
            for (stamp, level), status in zip(expected, got):
                assert same_stamp(status.header.stamp, stamp) and status_level(status) == level
            sent.extend(messages)

        burst()
        good = arrays_to_joint_state(NAMES, GOOD_Q, stamp_ns=1)
        assert h.send_all(topics.JOINT_COMMAND, [good])

        def arrived():
            return states and np.allclose(joint_state_to_arrays(
                states[-1], NAMES).position, GOOD_Q, atol=1e-6)
        assert h.probe.spin_until(arrived, 30.0), 'the robot must still follow a good command'
        # robot_node stamps each state on its timer grid (t0 + k/rate; late ticks caught up, a
        # stall over 0.5 s skipped): the stamps sit on that grid (to the 2.4e-7 s a float64
        # resolves at 1.8e9 s, too coarse for second differences), so the motion is checked
        # on the grid instants
        period = 1.0 / h.node.get_parameter('publish_rate').value
        t, Q = stream_arrays(states)
        k = np.rint((t - t[0]) / period)
        np.testing.assert_allclose(t - t[0], k * period, atol=5e-7)
        assert np.all(np.diff(k) >= 1)
        report = CHECKER.check(k * period, Q)
        assert report.ok, report.violations[:5]
        assert len(sent) >= ROBOT_TOTAL and h.received[topics.JOINT_COMMAND.name] == len(sent) + 1
        kinds = [command_kind(m) for m in sent]
        # (1000 commands gave 86-130 ok and 43-64 clamped in four runs, then 96 and 14: the
        # generator's mix varies from run to run, so the suite keeps 2000)
        assert kinds.count('bad') > len(
            sent) // 4 and kinds.count('ok') > 20 and kinds.count('clamped') > 20
        assert report.samples > 100
    finally:
        h.close()


# ----------------------------------------------------------------- obstacle_node

def marker_bad(m) -> bool:
    """Our oracle: a marker obstacle_node must reject."""
    if m.action not in (Marker.ADD, Marker.MODIFY, Marker.DELETE, Marker.DELETEALL):
        return True
    if m.action in (Marker.DELETE, Marker.DELETEALL):
        return False
    if m.type not in (Marker.SPHERE, Marker.CUBE, Marker.CYLINDER, Marker.TRIANGLE_LIST):
        return True
    if m.header.frame_id != 'base_link':
        return True
    o, p, s = m.pose.orientation, m.pose.position, m.scale
    if not finite((p.x, p.y, p.z, o.x, o.y, o.z, o.w, s.x, s.y, s.z)) or min(s.x, s.y, s.z) <= 0:
        return True
    return math.hypot(o.x, o.y, o.z, o.w) < 1e-9


def sphere_update(stamp_ns):
    clear = Marker(action=Marker.DELETEALL)
    m = Marker(type=Marker.SPHERE, action=Marker.ADD, ns='good', id=7)
    for mk in (clear, m):
        mk.header.frame_id = 'base_link'
        mk.header.stamp.sec, mk.header.stamp.nanosec = divmod(stamp_ns, 10 ** 9)
    m.pose.position.x, m.pose.position.y, m.pose.position.z = 0.2, 0.1, 0.05
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = 0.02
    return MarkerArray(markers=[clear, m])


def test_obstacle_node_serves_a_valid_set_through_fuzzed_updates():
    h = NodeHarness(ObstacleNode, 'fuzz_obstacle_probe')
    try:
        statuses, sets = h.probe.subscribe(
            topics.OBSTACLES_STATUS), h.probe.subscribe(
            topics.OBSTACLES)
        assert h.probe.wait_for_subscribers(topics.OBSTACLES_UPDATE)
        assert h.probe.spin_until(lambda: sets, 10.0)
        sent = []

        @bursts(marker_arrays(max_markers=3), 10, LIGHT_TOTAL)
        def burst(messages):
            start = len(statuses)
            assert h.send_all(topics.OBSTACLES_UPDATE, messages)
            assert h.probe.spin_until(lambda: len(statuses) >= start + len(messages), 10.0)
            got = statuses[start:]
            assert len(got) == len(messages), 'not exactly one status per update'
            for msg, status in zip(messages, got):
                if msg.markers:
                    assert same_stamp(status.header.stamp, msg.markers[0].header.stamp)
                if any(marker_bad(m) for m in msg.markers) or (
                        msg.markers and not canonical(msg.markers[0].header.stamp)):
                    assert status_level(status) == ERROR, (msg, status)
            # the published set is always a valid obstacle set
            latest = sets[-1]
            specs, rejected = marker_array_to_specs(latest, topics.BASE_FRAME)
            assert not rejected
            obstacles_from_specs(specs)
            solids_from_markers(latest)
            sent.extend(messages)
            n = len(statuses)
            assert h.send_all(topics.OBSTACLES_UPDATE, [sphere_update(len(sent))])
            assert h.probe.spin_until(lambda: len(statuses) > n
                                      and sets[-1].markers[-1].ns == 'good'
                                      and len(sets[-1].markers) == 2, 10.0)
            assert status_level(statuses[n]) == OK

        burst()
        assert len(sent) >= LIGHT_TOTAL
        assert h.received[topics.OBSTACLES_UPDATE.name] == len(sent) + len(sent) // 10
        assert sum(any(marker_bad(m) for m in msg.markers) for msg in sent) > len(sent) // 4
    finally:
        h.close()


# ----------------------------------------------------------------- planner_node

@pytest.fixture
def planner(request):
    """
    planner_node driving robot_node (so /joint_states is live.

    Without it, when the test is parametrized False, the probe alone publishes /joint_states).
    robot_node spins in its own thread, as its own process would: on the test's executor it would
    fall silent whenever the test works between spins, and planner_node (which streams from its own
    thread and times /joint_states by their reception) would rightly stop on stale states, then
    start the next plan from where the starved robot lagged.
    """
    h = NodeHarness(PlannerNode, 'fuzz_planner_probe')
    robot = RobotNode(context=h.probe.context) if getattr(request, 'param', True) else None
    if robot is not None:
        robot_executor = SingleThreadedExecutor(context=h.probe.context)
        robot_executor.add_node(robot)
        spinning = threading.Event()
        spinning.set()

        def spin_robot():
            while spinning.is_set():
                robot_executor.spin_once(timeout_sec=0.05)

        spinner = threading.Thread(target=spin_robot, name='fuzz_robot', daemon=True)
        spinner.start()
    h.statuses = h.probe.subscribe(topics.PLAN_STATUS)
    # deep: a probe starved on a loaded machine lost 30 setpoints from a KEEP_LAST 10 queue,
    # and the stream check saw the gap as a jump (0.8 rad in 313 ms)
    h.commands = h.probe.subscribe(topics.JOINT_COMMAND, depth=1000)
    h.trajectories = []
    deep = QoSProfile(depth=1000, reliability=topics.PLAN_TRAJECTORY.qos.reliability,
                      durability=topics.PLAN_TRAJECTORY.qos.durability)
    h.probe.node.create_subscription(topics.PLAN_TRAJECTORY.msg_class, topics.PLAN_TRAJECTORY.name,
                                     h.trajectories.append, deep)
    assert h.probe.wait_for_subscribers(
        topics.PLAN_REQUEST) and h.probe.wait_for_subscribers(
        topics.JOINT_STATES)
    assert h.send_all(topics.OBSTACLES, [MarkerArray(markers=[Marker(action=Marker.DELETEALL)])])
    yield h
    if robot is not None:
        # the spin ends first: an executor shut down from here while its thread waited in
        # spin() raised there ('NoneType' object has no attribute 'handle', its guard
        # condition gone)
        spinning.clear()
        spinner.join()
        robot_executor.shutdown()
        robot.destroy_node()
    h.close()


def plan_request(points, stamp_ns):
    msg = PoseArray(poses=[Pose() for _ in points])
    msg.header.frame_id = 'base_link'
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10 ** 9)
    for pose, p in zip(msg.poses, points):
        pose.position.x, pose.position.y, pose.position.z = (float(v) for v in p)
    return msg


def good_plan(h, stamp_ns, settle=0.2):
    # planner_node reads the reception times of /joint_states and rightly calls them stale
    # after a pause: a few fresh ones from robot_node first (settle s); without a robot the
    # caller has just sent a fresh state itself (settle 0: waiting would only age it)
    h.probe.spin_for(settle)
    start = len(h.statuses)
    assert h.send_all(topics.PLAN_REQUEST, [plan_request([GOOD_TIP], stamp_ns)])
    want = plan_request([GOOD_TIP], stamp_ns).header.stamp
    assert h.probe.spin_until(lambda: any(same_stamp(s.header.stamp, want)
                              for s in h.statuses[start:]), 20.0)
    status = next(s for s in h.statuses[start:] if same_stamp(s.header.stamp, want))
    assert status_level(status) == OK, status


def request_bad(msg) -> bool:
    return (msg.header.frame_id != 'base_link' or not msg.poses or not canonical(msg.header.stamp)
            or not all(finite((p.position.x, p.position.y, p.position.z)) for p in msg.poses))


def check_trajectories(h):
    """Every published trajectory is a valid message (times increase) and keeps the limits."""
    for traj in h.trajectories:
        arrays = joint_trajectory_to_arrays(
            traj, NAMES, require=(
                'positions', 'velocities', 'accelerations'))
        report = CHECKER.check(arrays.times, arrays.positions)
        assert report.ok, report.violations[:5]


def by_request(statuses):
    """
    planner_node's statuses keyed by the request they answer (request_seq.

    The n-th request it received; stamps may repeat): {seq: (answers, follow-ups)}.
    """
    keyed = {}
    for s in statuses:
        values = status_values(s)
        answers, follow_ups = keyed.setdefault(int(values['request_seq']), ([], []))
        (follow_ups if values.get('follow_up') == 'true' else answers).append(s)
    return keyed


def describe(status) -> str:
    return f'{status_level(status)} {status.status[0].message} {status_values(status)}'


# a follow-up (a second status for a request already answered) is the stop, pre-emption or
# re-plan of the motion it started
FOLLOW_UPS = {'cancelled', 'stale_joint_states', 'obstacles_unknown', 'replanned', 'superseded',
              'preempted'}


def test_planner_node_answers_2000_fuzzed_plan_requests(planner):
    """
    Every request gets exactly one answer, in its stamp, that names it (request_seq.

    Requests are numbered as received, and the harness knows how many were), ERROR for a bad one. A
    request cancelled before it streamed is answered by its ERROR 'cancelled'; a running motion
    that an empty request cancels gets one follow-up, ERROR 'cancelled', for the request whose
    answer was OK.
    """
    h = planner
    sent = {}   # request_seq -> message

    @bursts(pose_arrays(-0.35, 0.35, max_poses=3), 10)
    def burst(messages):
        first = h.received[topics.PLAN_REQUEST.name] + 1
        start = len(h.statuses)   # a burst's answers come after it is sent: key only those
        assert h.send_all(topics.PLAN_REQUEST, messages)
        seqs = range(first, first + len(messages))
        assert h.received[topics.PLAN_REQUEST.name] == seqs[-1]
        assert h.probe.spin_until(
            lambda: all(
                by_request(
                    h.statuses[start:]).get(
                    k, ((),))[0] for k in seqs), 60.0)
        keyed = by_request(h.statuses[start:])
        for k, msg in zip(seqs, messages):
            answers = keyed[k][0]
            assert len(answers) == 1, ('not exactly one answer',
                                       msg, [describe(a) for a in answers])
            assert same_stamp(answers[0].header.stamp, msg.header.stamp), (msg, answers[0])
            if not msg.poses and canonical(
                    msg.header.stamp) and msg.header.frame_id == 'base_link':
                # an empty request cancels what runs (OK 'cancelled'), else it is an ERROR
                assert status_values(
                    answers[0])['reason'] in (
                    'cancelled', 'empty_request'), answers[0]
                assert (
                    status_level(
                        answers[0]) == OK) == (
                    status_values(
                        answers[0])['reason'] == 'cancelled')
            elif request_bad(msg):
                assert status_level(answers[0]) == ERROR, (msg, answers[0])
            sent[k] = msg

    burst()
    streamed_before = len(h.commands)
    good_plan(h, 1)
    assert len(sent) >= TOTAL and h.received[topics.PLAN_REQUEST.name] == len(sent) + 1
    h.probe.spin_for(0.5)   # a last follow-up (a stop) may still come
    keyed = by_request(h.statuses)
    assert sorted(keyed) == list(range(1, len(sent) + 2)), 'a status naming a request never sent'
    for k, (answers, follow_ups) in keyed.items():
        assert len(answers) == 1, ('not exactly one answer', sent.get(k), answers)
        for f in follow_ups:
            assert status_values(f)['reason'] in FOLLOW_UPS, f
            assert same_stamp(f.header.stamp, answers[0].header.stamp), (answers[0], f)
            assert status_level(
                answers[0]) == OK and status_values(
                answers[0])['reason'] == 'ok', (answers, f)
        assert len(follow_ups) <= 1, follow_ups   # obstacles never change here: no re-plan
    assert sum(map(request_bad, sent.values())) > len(sent) // 4
    plans = planned(h.statuses)
    # a burst's newer request supersedes an older one still waiting: fewer plans than requests
    superseded = [s for s in h.statuses if status_values(s)['reason'] == 'superseded']
    # (the requests are random: 20-63 of these in runs at load 1-5, 10 at load 8, and once
    # only 4 plans in all, the good one's included; the floor only shows that planning was
    # exercised beyond the good request, the checks above and below are what matter)
    assert len(plans) >= 2 and len(plans) + len(superseded) >= 5
    assert h.probe.spin_until(lambda: len(h.trajectories) >= len(plans), 10.0)
    assert len(h.trajectories) == len(plans), 'a trajectory per planned motion'
    check_trajectories(h)
    # the last (good) motion streams to its end, so the stream holds at least one whole motion
    end = joint_trajectory_to_arrays(h.trajectories[-1], NAMES).positions[-1]
    assert h.probe.spin_until(lambda: np.allclose(joint_state_to_arrays(h.commands[-1],
                                                                        NAMES).position, end,
                                                  atol=1e-9), 30.0)
    # the stream holds the last motion, streamed to its end (above): of its setpoints (100 Hz,
    # the default rate_hz, over its duration) at least half reached the probe (on a loaded
    # machine some are lost to its KEEP_LAST 10 reader or skipped by a late stream thread: 37
    # of 45 and 65 of 83 beside three busy loops; a floor of 100 for the whole stream failed
    # once when the random bursts had left the robot near GOOD_TIP, 94 setpoints in all)
    duration = float(joint_trajectory_to_arrays(h.trajectories[-1], NAMES).times[-1])
    last = len(h.commands) - streamed_before
    assert last >= max(2, int(duration * 100.0) // 2), (last, duration)
    assert_safe_stream(h.commands, fresh_starts(h))


def test_planner_commands_stay_continuous_through_bursts_of_requests(planner):
    h = planner
    rng = np.random.default_rng(7)
    for k in range(40):
        Q = rng.uniform(MODEL.lower, MODEL.upper, size=(10, 6))
        Q[:, 0] = 0.0
        tips = CHECKER.frame_origins(Q)[:, -1]
        tips[rng.uniform(size=10) < 0.5] = rng.uniform(-0.35, 0.35,
                                                       size=3)   # some unreachable: refused
        start, streamed = len(h.statuses), len(h.commands)
        assert h.send_all(
            topics.PLAN_REQUEST, [
                plan_request(
                    [p], 10 * k + j + 1) for j, p in enumerate(tips)])
        assert h.probe.spin_until(lambda: len(h.statuses) >= start + 10, 30.0)
        # superseded requests are answered at once: let the burst's plan stream a little, so
        # the next burst pre-empts a running motion (none may run if all ten were refused)
        h.probe.spin_until(lambda: len(h.commands) >= streamed + 3, 1.0)
    assert h.probe.spin_until(lambda: len(h.commands) > 100, 15.0)
    plans = len(planned(h.statuses))
    assert h.probe.spin_until(lambda: len(h.trajectories) >= plans, 10.0)
    assert_safe_stream(h.commands, fresh_starts(h))


@pytest.mark.parametrize('planner', [False], indirect=True)
def test_planner_node_survives_fuzzed_joint_states_and_obstacle_sets(planner):
    """
    No robot here: the probe is the only /joint_states publisher, so every message is counted.

    A spoofed /joint_states may make the planner start from where the robot is not (no node can
    tell a plausible lie), so only the planned trajectories are checked. Before each good plan a
    good state is sent (older ones are stale: joint_state_timeout). Its /snake/joint_command
    subscription (it watches for other commanders) is fuzzed first, while it streams nothing, so
    that every message counted there is one of ours.
    """
    h = planner
    sent = {'joint_states': 0, 'obstacles': 0, 'good_states': 0, 'commands': 0}

    @bursts(joint_states(NAMES, -3.5, 3.5), 20, LIGHT_TOTAL)
    def command_burst(messages):
        assert h.send_all(topics.JOINT_COMMAND, messages)
        sent['commands'] += len(messages)

    def fresh_good_plan(stamp_ns):
        # a robot at rest: zero velocities (planner_node starts a motion from /joint_states
        # only when they show the robot at rest; a state without velocities would need a
        # second one at the same place)
        assert h.send_all(topics.JOINT_STATES, [arrays_to_joint_state(NAMES, GOOD_Q, np.zeros(6),
                                                                      stamp_ns=1)])
        sent['good_states'] += 1
        good_plan(h, stamp_ns, settle=0.0)

    @bursts(joint_states(NAMES, -3.5, 3.5), 20, LIGHT_TOTAL)
    def joint_burst(messages):
        assert h.send_all(topics.JOINT_STATES, messages)
        sent['joint_states'] += len(messages)
        fresh_good_plan(10 + sent['joint_states'])

    @bursts(marker_arrays(max_markers=2), 20, LIGHT_TOTAL)
    def obstacle_burst(messages):
        assert h.send_all(topics.OBSTACLES, messages)
        sent['obstacles'] += len(messages)
        assert h.send_all(
            topics.OBSTACLES, [
                MarkerArray(
                    markers=[
                        Marker(
                            action=Marker.DELETEALL)])])
        fresh_good_plan(10 ** 9 + sent['obstacles'])

    command_burst()
    assert sent['commands'] >= LIGHT_TOTAL
    assert h.received[topics.JOINT_COMMAND.name] == sent['commands']
    joint_burst()
    obstacle_burst()
    assert sent['joint_states'] >= LIGHT_TOTAL and sent['obstacles'] >= LIGHT_TOTAL
    assert h.received[topics.JOINT_STATES.name] == sent['joint_states'] + sent['good_states']
    assert h.received[topics.OBSTACLES.name] == sent['obstacles'] + LIGHT_TOTAL // 20 + 1
    check_trajectories(h)


# ----------------------------------------------------------------- teleop_node

def test_teleop_node_keeps_position_limits_under_fuzzed_inputs():
    """
    teleop_node alone.

    The probe tells it the pose once (no robot in the loop, so that the 8000 messages fit the
    suite's time) at a 20 Hz cycle, then the fuzz; a good target after every tenth burst keeps it
    commanding.
    """
    h = NodeHarness(
        TeleopNode,
        'fuzz_teleop_probe',
        parameter_overrides=[
            Parameter(
                'rate_hz',
                value=20.0)])
    try:
        statuses, commands = [], h.probe.subscribe(topics.JOINT_COMMAND)
        h.probe.node.create_subscription(topics.TELEOP_STATUS.msg_class,
                                         topics.TELEOP_STATUS.name, statuses.append,
                                         QoSProfile(
                                             depth=100,
                                             reliability=topics.TELEOP_STATUS.qos.reliability))
        # one obstacle in the workspace
        wall = sphere_update(1)
        assert h.probe.wait_for_subscribers(
            topics.TELEOP_CMD_VEL) and h.probe.wait_for_subscribers(
            topics.OBSTACLES)
        assert h.send_all(topics.JOINT_STATES, [arrays_to_joint_state(NAMES, GOOD_Q, stamp_ns=1)])
        assert h.send_all(topics.OBSTACLES, [wall])
        sent, targets = {}, [0]

        def rejections(start):
            return [s for s in statuses[start:] if status_level(s) == ERROR]

        def run(topic, strategy, bad):
            sent[topic.name] = 0

            @bursts(strategy, 20, LIGHT_TOTAL)
            def burst(messages):
                start = len(statuses)
                assert h.send_all(topic, messages)
                n_bad = sum(map(bad, messages))
                assert h.probe.spin_until(lambda: len(rejections(start)) >= n_bad, 10.0)
                # also refused: non-convex meshes, unknown DELETEs...
                if topic is topics.OBSTACLES:
                    assert len(rejections(start)) >= n_bad
                else:                           # (a late extra status would fail the next burst)
                    assert len(rejections(start)) == n_bad, 'each bad input gets one ERROR status'
                sent[topic.name] += len(messages)
                # a target every 200 messages (full counts) or 100 (suite): real motion to check
                if sent[topic.name] % (200 if FULL_COUNTS else 100) == 0:
                    targets[0] += 1   # up and down by turns: each target is a motion
                    target = array_to_point_stamped(GOOD_TIP + [0.0, 0.0,
                                                                -0.01 * (-1) ** targets[0]], 1,
                                                    'base_link')
                    assert h.send_all(topics.TELEOP_TARGET, [target])
            burst()

        def twist_bad(t):
            return not finite((t.linear.x, t.linear.y, t.linear.z,
                              t.angular.x, t.angular.y, t.angular.z))

        def target_bad(p):
            return p.header.frame_id != 'base_link' or not finite(
                (p.point.x, p.point.y, p.point.z))

        run(topics.TELEOP_CMD_VEL, twists(), twist_bad)
        run(topics.TELEOP_TARGET, point_stampeds(), target_bad)
        run(topics.OBSTACLES, marker_arrays(max_markers=2),
            lambda m: any(marker_bad(x) for x in m.markers))
        assert h.send_all(topics.OBSTACLES, [wall])
        # marker sets may be refused beyond what marker_bad counts (non-convex meshes, unknown
        # DELETEs...): let the last of those refusals arrive before the next run counts its own
        quiet = [len(rejections(0)), time.monotonic()]

        def settled():
            if len(rejections(0)) != quiet[0]:
                quiet[:] = [len(rejections(0)), time.monotonic()]
            return time.monotonic() - quiet[1] >= 0.5
        assert h.probe.spin_until(settled, 10.0)
        # a spoofed /joint_states may move teleop's idea of the pose (commands then jump: no
        # node can tell a plausible lie), so only the position limits are checked here
        run(topics.JOINT_STATES, joint_states(NAMES, -3.5, 3.5), lambda m: False)
        assert len(commands) > 100
        _, Q = stream_arrays(commands)
        assert np.all(MODEL.within_limits(Q, tol=1e-9))
        assert all(n >= LIGHT_TOTAL for n in sent.values()), sent
    finally:
        h.close()


def test_sampled_trajectory_times_survive_nanosecond_rounding():
    from snake_planner.timing import cycloid_trajectory
    motion = cycloid_trajectory(MODEL, np.vstack([np.zeros(6), GOOD_Q]))
    stop = motion.stop_at(motion.duration - 1e-10, MODEL)                # 0.1 ns before the end
    full = stop.then(cycloid_trajectory(MODEL, np.vstack([stop.end, np.zeros(6)])))
    sampled = full.sample(0.01)
    from snake_msgs_bridge.trajectory import arrays_to_joint_trajectory
    msg = arrays_to_joint_trajectory(NAMES, sampled.t, sampled.q, sampled.qd, sampled.qdd)
    joint_trajectory_to_arrays(msg, NAMES)
