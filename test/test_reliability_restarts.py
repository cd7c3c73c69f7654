"""Restarts: kill -9 each node in turn during a planner run (system test, real processes).

Stack: description_node, obstacle_node (default scene), robot_node, planner_node. While
the robot follows a plan round the paper's circle, each node in turn gets SIGKILL and is
started again. Checked: the others keep running; the restarted node recovers its state
from the latched (transient_local) topics — description and obstacles are published
again, the planner gets the obstacle set back and plans — and the recovery time (from the
new process appearing in the graph) is printed, not asserted (a loaded machine); every
/snake/joint_command the robot receives over the whole run keeps the joint position,
velocity and acceleration limits and the clearance margin to the scene (independent
checker); when the planner dies the robot holds its position.
"""
import time

import numpy as np
import pytest
from geometry_msgs.msg import Point, Pose, PoseArray
from rclpy.qos import QoSProfile
from safety_oracle import SafetyChecker, solids_from_markers
from snake_description import default_model
from snake_description.paths import paper_circle
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import OK, status_level, status_values
from snake_msgs_bridge.joint_state import joint_state_to_arrays
from snake_msgs_bridge.probe import Probe
from snake_msgs_bridge.stamps import ns_to_time, time_to_ns

pytestmark = pytest.mark.system
MODEL = default_model()
CHECKER = SafetyChecker(MODEL)
STACK = {'description_node': ('snake_description', {}), 'obstacle_node': ('snake_planner', {'scene': 'default'}),
         'robot_node': ('snake_dynamics', {}), 'planner_node': ('snake_planner', {})}


def plan_request(points, stamp_ns):
    msg = PoseArray()
    msg.header.frame_id = topics.BASE_FRAME
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.poses = [Pose(position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))) for p in points]
    return msg


def test_kill_9_each_node_during_a_planner_run(start_node):
    procs = {name: start_node(pkg, name, params=params) for name, (pkg, params) in STACK.items()}
    recovery = {}
    with Probe('restart_probe') as probe:
        deep = QoSProfile(depth=100000, reliability=topics.JOINT_COMMAND.qos.reliability)
        commands, states = [], []
        probe.node.create_subscription(topics.JOINT_COMMAND.msg_class, topics.JOINT_COMMAND.name, commands.append, deep)
        probe.node.create_subscription(topics.JOINT_STATES.msg_class, topics.JOINT_STATES.name, states.append, deep)
        statuses, sets = probe.subscribe(topics.PLAN_STATUS), probe.subscribe(topics.OBSTACLES)
        assert probe.spin_until(lambda: sets and states, 30.0), {n: p.output()[-500:] for n, p in procs.items()}
        assert probe.wait_for_subscribers(topics.PLAN_REQUEST, timeout=30.0)
        scene = solids_from_markers(sets[-1])
        circle = paper_circle(12)
        stamp = [0]

        def plan(points, timeout=30.0):
            """Ask until the planner answers OK: it says 'no_obstacles' until it has the set (and
            'no_joint_state' until /joint_states arrived), and
            a request sent before a restarted planner's subscription matched is not seen (the
            killed one's endpoints linger in the graph until their lease runs out)."""
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                stamp[0] += 1
                start = len(statuses)
                probe.publish(topics.PLAN_REQUEST, plan_request(points, stamp[0]))
                if not probe.spin_until(lambda: len(statuses) > start, 2.0):
                    continue
                if status_values(statuses[-1])['reason'] not in ('no_obstacles', 'no_joint_state'):
                    assert status_level(statuses[-1]) == OK, statuses[-1].status[0].message
                    return
                probe.spin_for(0.05)
            raise AssertionError(f'no plan within {timeout} s:\n' + procs['planner_node'].output()[-2000:])

        def settled():
            """The robot holds still, where the last command (moved on by its velocity for
            robot_node's velocity_timeout) left the setpoint."""
            if len(states) < 3 or not commands:
                return False
            q = [joint_state_to_arrays(m, MODEL.joint_names).position for m in states[-3:]]
            last = joint_state_to_arrays(commands[-1], MODEL.joint_names).position
            return np.allclose(q[0], q[-1], atol=1e-9) and np.allclose(q[-1], last, atol=0.25)

        plan(circle)
        for k, name in enumerate(['obstacle_node', 'description_node', 'robot_node', 'planner_node']):
            probe.spin_for(0.3)                                   # mid-motion
            procs[name].kill()
            pkg, params = STACK[name]
            # the killed node lingers in the graph until its lease runs out: the new one is
            # up when one more node of that name is listed
            ghosts = probe.node.get_node_names().count(name)
            spawned, spawned_wall_ns = time.monotonic(), time.time_ns()
            procs[name] = start_node(pkg, name, params=params)
            assert probe.spin_until(lambda: probe.node.get_node_names().count(name) > ghosts, 30.0), \
                procs[name].output()
            seen = time.monotonic()
            if name in ('obstacle_node', 'description_node'):
                topic = topics.OBSTACLES if name == 'obstacle_node' else topics.ROBOT_DESCRIPTION
                fresh = []
                sub = probe.node.create_subscription(topic.msg_class, topic.name, fresh.append, topic.qos)
                assert probe.spin_until(lambda: fresh, 20.0), procs[name].output()
                probe.node.destroy_subscription(sub)
                if name == 'obstacle_node':
                    assert len(solids_from_markers(fresh[-1])) == len(scene)
            elif name == 'robot_node':      # states stamped by the new process
                assert probe.spin_until(lambda: time_to_ns(states[-1].header.stamp) > spawned_wall_ns, 20.0), \
                    procs[name].output()
            else:
                n_cmd = len(commands)
                assert probe.spin_until(settled, 30.0), 'the robot must hold its last setpoint'
                assert len(commands) == n_cmd, 'commands while the planner is dead'
                assert probe.wait_for_subscribers(topics.PLAN_REQUEST, timeout=30.0)
                plan(circle[::-1])                                # from the obstacle set it got back
            done = time.monotonic()
            recovery[name] = (done - seen, done - spawned)
            for other, proc in procs.items():
                assert proc.alive(), f'{other} died when {name} was killed:\n{proc.output()[-2000:]}'
            if name != 'planner_node':
                probe.spin_until(settled, 30.0)
                plan(circle[::-1] if k % 2 == 0 else circle)
        assert probe.spin_until(settled, 60.0)

    t = np.array([time_to_ns(m.header.stamp) * 1e-9 for m in commands])
    Q = np.array([joint_state_to_arrays(m, MODEL.joint_names).position for m in commands])
    report = CHECKER.check(t, Q, scene)
    for name, (from_graph, from_spawn) in recovery.items():
        print(f'{name}: recovered {from_graph:.2f} s after it appeared in the graph ({from_spawn:.2f} s after spawn)')
    print(f'{report.samples} commands checked, min clearance {report.min_clearance * 1e3:.2f} mm, '
          f'{len(report.violations)} violations')
    assert report.samples > 200
    assert report.ok, report.violations[:5]
