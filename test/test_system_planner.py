"""
End to end across processes: obstacle_node + planner_node + robot_node on a private domain.

The executed /joint_states must stay collision-free (independent coal checker).
"""
from pathlib import Path
import sys

from geometry_msgs.msg import Point, Pose, PoseArray
import numpy as np
import pytest
from snake_description import default_model, frame_poses
from snake_description.paths import paper_circle
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import OK, status_level, status_values
from snake_msgs_bridge.joint_state import joint_state_to_arrays
from snake_msgs_bridge.stamps import ns_to_time, time_to_ns
from snake_msgs_bridge.testing.probe import Probe
from snake_msgs_bridge.trajectory import joint_trajectory_to_arrays
from snake_planner.obstacles import load_scene, scene_path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / 'snake_planner' / 'test'))
# planner_checks lives in the planner's test folder, put on the path just above
from planner_checks import min_clearance  # noqa: E402, I100

pytestmark = pytest.mark.system
MODEL = default_model()


def _request(points, stamp_ns):
    msg = PoseArray()
    msg.header.frame_id = topics.BASE_FRAME
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.poses = [Pose(position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))) for p in points]
    return msg


def test_planned_circle_is_executed_collision_free(start_node):
    obstacles = start_node('snake_planner', 'obstacle_node', params={'scene': 'default'})
    robot = start_node('snake_dynamics', 'robot_node')
    with Probe('planner_system_probe') as probe:
        sets = probe.subscribe(topics.OBSTACLES)
        assert probe.spin_until(lambda: sets, 20.0), obstacles.output()
        # the planner starts after the set was published: it must still receive it (latched)
        planner = start_node('snake_planner', 'planner_node')
        status, traj = probe.subscribe(topics.PLAN_STATUS), probe.subscribe(topics.PLAN_TRAJECTORY)
        states = probe.subscribe(topics.JOINT_STATES)
        assert probe.wait_for_subscribers(topics.PLAN_REQUEST, timeout=20.0), planner.output()
        assert probe.spin_until(lambda: states, 20.0), robot.output()
        P = paper_circle(10)
        # discovery of the latched set and of robot_node may take a moment: 'no_obstacles'
        # and 'no_joint_state' (the probe's states are no proof the planner has one) mean ask again
        for stamp in range(1, 40):
            probe.publish(topics.PLAN_REQUEST, _request(P, stamp))
            assert probe.spin_until(lambda: len(status) >= stamp, 30.0), planner.output()
            if status_values(status[-1])['reason'] not in ('no_obstacles', 'no_joint_state'):
                break
            probe.spin_for(0.5)
        assert status_level(status[-1]) == OK, status[-1].status[0].message
        assert probe.spin_until(lambda: traj, 10.0)
        assert time_to_ns(status[-1].header.stamp) == stamp == time_to_ns(traj[0].header.stamp)
        plan = joint_trajectory_to_arrays(traj[0], MODEL.joint_names)
        final = plan.positions[-1]
        start = len(states)

        def arrived():
            q = joint_state_to_arrays(states[-1], MODEL.joint_names).position
            return len(states) > start + 50 and np.allclose(q, final, atol=1e-6)

        assert probe.spin_until(arrived, plan.times[-1] + 30.0), robot.output()
        executed = np.array([joint_state_to_arrays(m, MODEL.joint_names).position
                             for m in states[start:]])
        d, where = min_clearance(MODEL, executed, load_scene(scene_path('default')))
        assert d.min() >= MODEL.clearance_margin, (d.min(), where[int(np.argmin(d))])
        tips = frame_poses(MODEL, executed)[:, -1, :3, 3]
        passed = [np.min(np.linalg.norm(tips - p, axis=1)) for p in P]
        # the executed tip went through every via-point (the robot tracks 100 Hz setpoints
        # that a loaded machine may deliver late, hence millimetres rather than microns)
        assert max(passed) < 5e-3, passed
        assert float(status_values(status[-1])['min_clearance_m']) >= MODEL.clearance_margin
        # a burst of 60 requests the client sends without taking anything meanwhile: each
        # gets exactly one answer (superseded, the last planned); with the topics' depth of 10
        # a client that fell behind lost statuses from its reader's history
        burst = list(range(stamp + 1, stamp + 61))
        for s in burst:
            probe.publish(topics.PLAN_REQUEST, _request(P[:3] if s % 2 else P[3:6], s))

        def answers():
            return [m for m in status if time_to_ns(m.header.stamp) in burst
                    and 'follow_up' not in status_values(m)]

        assert probe.spin_until(lambda: len(answers()) >= len(burst), 60.0), (
            sorted(set(burst) - {time_to_ns(m.header.stamp) for m in answers()}))
        probe.spin_for(0.5)
        assert sorted(time_to_ns(m.header.stamp) for m in answers()) == burst
        assert status_level(answers()[-1]) == OK, answers()[-1].status[0].message
    for proc in (obstacles, robot, planner):
        assert proc.alive(), proc.output()


def test_obstacle_node_with_a_missing_scene_exits_with_an_error(start_node, tmp_path):
    proc = start_node('snake_planner', 'obstacle_node',
                      params={'scene': str(tmp_path / 'nowhere.yaml')})
    assert proc.proc.wait(timeout=30) == 1
    assert 'cannot load the scene' in proc.output()
