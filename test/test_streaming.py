"""
The planner's setpoint stream across processes (robot_node, obstacle_node, planner_node.

The probe listens): planning never pauses the stream, pre-emption is continuous, and a robot that
falls silent gets a controlled stop. Limits and clearance are checked by the independent
test/safety_oracle.py (finite differences of the commanded positions at their stamps, pinocchio FK,
coal distances). The thresholds are loose (a shared, loaded test machine); bench/streaming.py
measures the real figures.
"""

import os

from geometry_msgs.msg import Point, Pose, PoseArray
import numpy as np
import pytest
from rclpy.qos import QoSProfile
from snake_description import default_model
from snake_description.paths import paper_circle
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import ERROR, OK, status_level, status_values, WARN
from snake_msgs_bridge.joint_state import joint_state_to_arrays
from snake_msgs_bridge.stamps import ns_to_time, time_to_ns
from snake_msgs_bridge.testing.probe import Probe
from testkit.safety_oracle import SafetyChecker, solids_from_markers

pytestmark = pytest.mark.system
MODEL = default_model()
CHECKER = SafetyChecker(MODEL)
RATE_HZ = 100.0


def request(points, stamp_ns):
    msg = PoseArray()
    msg.header.frame_id = topics.BASE_FRAME
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.poses = [Pose(position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))) for p in points]
    return msg


def start_stack(start_node, **planner):
    procs = {
        'robot_node': start_node('snake_dynamics', 'robot_node'),
        'obstacle_node': start_node('snake_planner', 'obstacle_node', params={'scene': 'default'}),
        'planner_node': start_node(
            'snake_planner',
            'planner_node',
            params={'rate_hz': RATE_HZ, 'joint_state_timeout': 0.5, **planner},
        ),
    }
    return procs


def listen(probe):
    deep = QoSProfile(depth=100000, reliability=topics.JOINT_COMMAND.qos.reliability)
    commands = []
    probe.node.create_subscription(
        topics.JOINT_COMMAND.msg_class, topics.JOINT_COMMAND.name, commands.append, deep
    )
    statuses, sets, states = (
        probe.subscribe(topics.PLAN_STATUS),
        probe.subscribe(topics.OBSTACLES),
        probe.subscribe(topics.JOINT_STATES),
    )
    return commands, statuses, sets, states


def first_plan(probe, statuses, points, stamp, timeout=120.0):
    """Ask until the planner answers OK (it says no_obstacles / no_joint_state at first)."""
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        n = len(statuses)
        probe.publish(topics.PLAN_REQUEST, request(points, stamp))
        # the planning child process starts with the node (seconds on a loaded machine)
        if probe.spin_until(lambda: len(statuses) > n, 2.0 if stamp % 1000 == 0 else 60.0):
            if status_level(statuses[-1]) == OK:
                return
            assert status_values(statuses[-1])['reason'] in (
                'no_obstacles',
                'no_joint_state',
                'superseded',
            )
            if status_values(statuses[-1])['reason'] == 'superseded':
                continue
        probe.spin_for(0.1)
        stamp += 1
    raise AssertionError('no plan')


def arrays(commands):
    ns = np.array([time_to_ns(c.header.stamp) for c in commands], dtype=np.int64)
    q = np.array(
        [
            joint_state_to_arrays(c, MODEL.joint_names, require=('position', 'velocity')).position
            for c in commands
        ]
    )
    qd = np.array(
        [
            joint_state_to_arrays(c, MODEL.joint_names, require=('position', 'velocity')).velocity
            for c in commands
        ]
    )
    return ns, q, qd


def thread_scheduling(pid: int) -> list[tuple[int, int]]:
    """Return (policy, nice) of every thread of process `pid`, read from /proc."""
    rows = []
    for tid in os.listdir(f'/proc/{pid}/task'):
        with open(f'/proc/{pid}/task/{tid}/stat') as f:
            fields = f.read().rsplit(')', 1)[1].split()
        rows.append((int(fields[38]), int(fields[16])))
    return rows


def test_fifty_preempting_requests_never_pause_the_stream(start_node):
    procs = start_stack(start_node, profile='smooth')
    with Probe('stream_probe') as probe:
        commands, statuses, sets, states = listen(probe)
        assert probe.spin_until(lambda: sets and states, 30.0), {
            n: p.output()[-500:] for n, p in procs.items()
        }
        assert probe.wait_for_subscribers(topics.PLAN_REQUEST, timeout=30.0)
        circle = paper_circle(20)
        first_plan(probe, statuses, circle[:10], 1_000)
        assert probe.spin_until(lambda: len(commands) > 20, 10.0)
        if os.geteuid() == 0:   # allowed: the stream thread real-time; by default (thread_nice
            # 0) every other thread left at nice 0, so no other process is starved
            rows = thread_scheduling(procs['planner_node'].pid)
            assert sum(policy == os.SCHED_FIFO for policy, _ in rows) == 1, rows
            assert all(nice == 0 for policy, nice in rows if policy != os.SCHED_FIFO), rows
        begin = len(commands)
        sent = []
        for k in range(50):  # pre-empting requests every 40 ms, 5 via-points each
            stamp = 2_000 + k
            first = (k % 4) * 5
            points = circle[first:first + 5][::1 if k % 2 else -1]
            probe.publish(topics.PLAN_REQUEST, request(points, stamp))
            sent.append(stamp)
            probe.spin_for(0.04)

        def answered():
            return {time_to_ns(s.header.stamp) for s in statuses} >= set(sent)

        assert probe.spin_until(answered, 60.0), procs['planner_node'].output()[-3000:]
        end = len(commands)
        assert probe.spin_until(lambda: len(commands) > end + 10, 10.0)
        probe.spin_for(0.2)
        scene = solids_from_markers(sets[-1])
    last = {}
    for s in statuses:
        last.setdefault(time_to_ns(s.header.stamp), []).append(s)
    levels = [status_level(last[k][-1]) for k in sent]
    reasons = [status_values(last[k][-1])['reason'] for k in sent]
    assert all(lv in (OK, WARN, ERROR) for lv in levels)
    assert OK in levels and status_level(last[sent[-1]][-1]) == OK, reasons
    # a request's last status: its plan, or a later one's pre-emption of it
    assert set(reasons) <= {'ok', 'superseded', 'preempted', 'blocked', 'no_transition',
                            'unreachable'}, reasons
    ns, q, qd = arrays(commands[begin:end])
    gaps = np.diff(ns) * 1e-9
    print(
        f'{len(ns)} setpoints while 50 requests arrived: largest gap {gaps.max() * 1e3:.1f} ms, '
        f'p99 {np.percentile(gaps, 99) * 1e3:.1f} ms; '
        f'statuses {dict(zip(*np.unique(reasons, return_counts=True)))}'
    )
    assert gaps.max() <= 3.0 / RATE_HZ, f'a gap of {gaps.max() * 1e3:.1f} ms'
    ns, q, qd = arrays(commands)
    report = CHECKER.check((ns - ns[0]) * 1e-9, q, scene)
    assert report.ok, report.violations[:5]
    # continuous in velocity too: the commanded velocities change no faster than the limits allow
    dt = np.diff(ns)[:, None] * 1e-9
    assert np.all(np.abs(np.diff(qd, axis=0)) <= MODEL.acceleration_limit * dt * (1 + 1e-6) + 1e-9)


def test_joint_states_cut_mid_motion_stream_a_stop_to_rest_and_one_error(start_node):
    procs = start_stack(start_node)
    with Probe('stream_probe') as probe:
        commands, statuses, sets, states = listen(probe)
        assert probe.spin_until(lambda: sets and states, 30.0), {
            n: p.output()[-500:] for n, p in procs.items()
        }
        assert probe.wait_for_subscribers(topics.PLAN_REQUEST, timeout=30.0)
        first_plan(probe, statuses, paper_circle(12), 7_000)
        stamp = time_to_ns(statuses[-1].header.stamp)
        assert probe.spin_until(lambda: len(commands) > 60, 10.0)
        n_moving = len(commands)
        procs['robot_node'].kill()  # SIGKILL: /joint_states stop mid-motion

        def stale():
            return [s for s in statuses
                    if time_to_ns(s.header.stamp) == stamp and status_level(s) == ERROR]

        assert probe.spin_until(stale, 10.0), procs['planner_node'].output()[-2000:]
        probe.spin_for(0.5)
        scene = solids_from_markers(sets[-1])
    errors = stale()
    assert len(errors) == 1 and status_values(errors[0])['reason'] == 'stale_joint_states'
    values = status_values(errors[0])
    ns, q, qd = arrays(commands)
    assert np.abs(qd[n_moving - 1]).max() > 0.05, 'it was moving when the states stopped'
    # streamed to rest: the last setpoint at rest, reached from the one before within what the
    # acceleration limit allows over their stamps (a late tick can make that one land short of
    # the stop's end, so it need not be at rest itself)
    last_dt = (ns[-1] - ns[-2]) * 1e-9
    assert np.all(qd[-1] == 0.0), qd[-1]
    assert np.all(np.abs(q[-1] - q[-2])
                  <= 0.5 * MODEL.acceleration_limit * last_dt ** 2 * (1 + 1e-6) + 1e-12), (
        q[-1] - q[-2], last_dt)
    assert float(values['stop_duration_s']) > 0.0
    report = CHECKER.check((ns - ns[0]) * 1e-9, q, scene)
    assert report.ok, report.violations[:5]
    gaps = np.diff(ns[n_moving:]) * 1e-9
    assert gaps.max() <= 3.0 / RATE_HZ, f'a gap of {gaps.max() * 1e3:.1f} ms during the stop'
