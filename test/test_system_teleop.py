"""
Issue 12's regression scenarios across processes (teleop_node, robot_node).

teleop_node and robot_node as separate processes, started where robot_node starts (q = 0, the
stretched pose), as the regression scenarios of issue 12: +x stays under the tip speed cap (it is
blocked by the workspace: nothing may move), and the paper circle's centre is reached from q = 0
within 1 mm in under distance / max_tip_speed + 2 s, with no obstacles and in the default scene
(obstacle_node, and teleop_node with require_obstacles, as the launch file starts them).
Setpoints are read off /snake/joint_command and checked with pinocchio FK and coal distances to
the markers obstacle_node published (testkit/safety_oracle.py) and their stamps; the robot's
own /joint_states too: the simulated tip keeps the cap (robot_node plays a stream back by its
stamps). The status never says ok or idle while the tip has not arrived and is not moving.
"""
import time

from geometry_msgs.msg import PointStamped, Twist, Vector3
import numpy as np
import pytest
from snake_description import default_model
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import status_values
from snake_msgs_bridge.joint_state import joint_state_to_arrays
from snake_msgs_bridge.testing.probe import Probe
from snake_msgs_bridge.testing.stamp_seconds import stamp_seconds
from testkit.safety_oracle import SafetyChecker, solids_from_markers

pytestmark = pytest.mark.system
MODEL = default_model()
CAP = 0.02
CENTRE = np.array([0.19, 0.02, 0.13])


@pytest.fixture(scope='module')
def checker():
    return SafetyChecker(MODEL)


def tips_of(checker, msgs):
    q = np.array([joint_state_to_arrays(m, MODEL.joint_names).position for m in msgs])
    t = stamp_seconds(msgs)
    return checker.frame_origins(q)[:, -1], t, q


def worst_speed(checker, msgs):
    if len(msgs) < 2:
        return 0.0
    tips, t, _ = tips_of(checker, msgs)
    return float((np.linalg.norm(np.diff(tips, axis=0), axis=1) / np.diff(t)).max())


def rig(start_node, probe, scene=None):
    robot = start_node('snake_dynamics', 'robot_node')
    # with obstacle_node, as the launch file: no motion before teleop_node has the set (its
    # discovery of obstacle_node can lag the probe's on a loaded machine: seen, a motion
    # started without the set and stopped 'stalled' inside an obstacle that came later)
    teleop = start_node('snake_planner', 'teleop_node',
                        params={'require_obstacles': True} if scene is not None else None)
    # deep histories: a loaded machine may deliver bursts (nothing may be lost to the check)
    states = probe.subscribe(topics.JOINT_STATES, depth=1000)
    commands = probe.subscribe(topics.JOINT_COMMAND, depth=1000)
    statuses = probe.subscribe(topics.TELEOP_STATUS)
    obstacles = probe.subscribe(topics.OBSTACLES)
    if scene is not None:
        start_node('snake_planner', 'obstacle_node', params={'scene': scene})
        assert probe.spin_until(lambda: obstacles, 30.0), 'no obstacles published'
    assert probe.wait_for_subscribers(topics.TELEOP_TARGET, timeout=30.0), teleop.output()
    assert probe.spin_until(lambda: len(states) > 5, 30.0), robot.output()
    # teleop_node has a joint state (and the latched obstacles): its subscriptions are in the
    # graph beside the probe's, and robot_node (100 Hz) has published 10 more states since
    inputs = [topics.JOINT_STATES] + ([topics.OBSTACLES] if scene is not None else [])
    assert probe.spin_until(lambda: all(probe.node.count_subscribers(t.name) >= 2
                                        for t in inputs), 30.0), teleop.output()
    seen = len(states)
    assert probe.spin_until(lambda: len(states) >= seen + 10, 10.0), robot.output()
    return states, commands, statuses, obstacles


def test_plus_x_from_q0_stays_under_the_cap(start_node, checker):
    with Probe('teleop_system_x') as probe:
        states, commands, statuses, _ = rig(start_node, probe)
        first = len(states)
        twist = Twist(linear=Vector3(x=1.0))       # capped at max_tip_speed
        timer = probe.node.create_timer(0.05, lambda: probe.publish(topics.TELEOP_CMD_VEL, twist))
        probe.spin_for(2.0)
        probe.node.destroy_timer(timer)
        probe.spin_for(0.5)
        assert commands, 'teleop_node sent nothing'
        assert worst_speed(checker, commands) <= CAP * 1.01
        assert worst_speed(checker, states[first:]) <= CAP * 1.01
        reasons = [status_values(s)['reason'] for s in statuses]
        # blocked from the first cycle on: never 'ok' after the motion's first (at-rest) setpoint
        assert 'workspace_boundary' in reasons
        assert 'ok' not in reasons[reasons.index('workspace_boundary'):]


def centre_from_q0(start_node, checker, scene):
    with Probe(f'teleop_system_centre_{scene or "empty"}') as probe:
        states, commands, statuses, obstacles = rig(start_node, probe, scene)
        solids = solids_from_markers(obstacles[-1]) if scene is not None else []
        tips, _, _ = tips_of(checker, states[-1:])
        bound = float(np.linalg.norm(CENTRE - tips[0])) / CAP + 2.0
        first = len(states)
        goal = PointStamped()
        goal.header.frame_id = topics.BASE_FRAME
        goal.point.x, goal.point.y, goal.point.z = (float(v) for v in CENTRE)
        sent = time.monotonic()
        probe.publish(topics.TELEOP_TARGET, goal)

        def reached():
            return np.linalg.norm(tips_of(checker, states[-1:])[0][0] - CENTRE) < 1e-3
        assert probe.spin_until(reached, bound + 20.0), [
            status_values(s)['reason'] for s in statuses]
        took = time.monotonic() - sent
        probe.spin_for(0.5)
        # the command stream's own clock (stamps: the core's grid) and the wall clock
        _, t, Q = tips_of(checker, commands)
        assert t[-1] - t[0] < bound, (t[-1] - t[0], bound)
        assert took < bound + 1.0, (took, bound)     # + 1 s for discovery and a loaded machine
        assert worst_speed(checker, commands) <= CAP * 1.01
        report = checker.check(t, Q, solids)
        assert report.ok, report.violations[:5]
        ctips, _, _ = tips_of(checker, commands)
        u = (CENTRE - ctips[0]) / np.linalg.norm(CENTRE - ctips[0])
        d = ctips - ctips[0]
        assert np.linalg.norm(d - np.outer(d @ u, u), axis=1).max() <= 5e-4     # the straight line
        assert np.linalg.norm(ctips[-1] - CENTRE) < 1e-3
        # the simulated robot: its own tip under the cap, its joints clear of the obstacles
        robot_speed = worst_speed(checker, states[first:])
        assert robot_speed <= CAP * 1.01, robot_speed
        _, ts, Qs = tips_of(checker, states[first:])
        assert checker.check(ts, Qs, solids).ok
        reasons = [status_values(s)['reason'] for s in statuses]
        assert reasons[-1] == 'idle', reasons
        assert not {'stalled', 'singular', 'joint_space'} & set(reasons), reasons
        return took, bound, robot_speed


def test_circle_centre_reached_from_q0_in_time(start_node, checker):
    centre_from_q0(start_node, checker, None)


def test_circle_centre_reached_from_q0_in_the_default_scene(start_node, checker):
    took, bound, robot_speed = centre_from_q0(start_node, checker, 'default')
    print(f'default scene: centre reached in {took:.3f} s (bound {bound:.3f} s), robot tip '
          f'speed / cap {robot_speed / CAP:.4f}')
