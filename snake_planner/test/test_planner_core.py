"""Planning core: cycloid time law, stops, and plans checked by independent references
(planner_checks: coal pair loop on the description FK, finite-difference limits)."""
import math

import numpy as np
import pytest
from planner_checks import check_limits, min_clearance
from snake_description import default_model, tip_position
from snake_description.paths import paper_circle
from snake_kinematics.geometric import configuration
from snake_planner.collision import CollisionWorld
from snake_planner.obstacles import Obstacle, load_scene, pose_from_xyz_rpy, scene_path
from snake_planner.planning import PlannerOptions, PlanningError, plan
from snake_planner.timing import Cycloid, cycloid_duration, cycloid_trajectory

MODEL = default_model()
DEFAULT = load_scene(scene_path('default'))


def test_cycloid_rest_points_and_peaks():
    T, dq = 0.8, np.array([0.001, 0.3, -0.5, 0.2, 0.0, 1.0])
    law = Cycloid(T)
    s, sd, sdd = law(np.array([0.0, T]))
    np.testing.assert_allclose(s, [0, 1], atol=1e-15)
    np.testing.assert_allclose(sd, 0, atol=1e-15)
    np.testing.assert_allclose(sdd, 0, atol=1e-12)
    t = np.linspace(0, T, 100001)
    s, sd, sdd = law(t)
    # derivatives by finite differences of s itself, and the peaks docs/robot.md predicts
    np.testing.assert_allclose(np.gradient(s, t)[1:-1], sd[1:-1], atol=1e-6)
    assert abs(np.max(np.abs(dq[5] * sd)) - 2 * abs(dq[5]) / T) < 1e-9
    assert abs(np.max(np.abs(dq[5] * sdd)) - 2 * math.pi * abs(dq[5]) / T ** 2) < 1e-6


def test_cycloid_duration_is_the_shortest_within_limits():
    v, a = MODEL.velocity_limit, MODEL.acceleration_limit
    for dq in (np.array([0.002, 0, 0, 0, 0, 0]), np.array([0, 1.5, 0, 0, 0, 0]), np.array([0, 0.01, 0, 0.02, 0, 0])):
        T = cycloid_duration(dq, v, a)
        vel = 2 * np.abs(dq) / T / v
        acc = 2 * math.pi * np.abs(dq) / T ** 2 / a
        assert max(vel.max(), acc.max()) == pytest.approx(1.0, abs=1e-12)
    assert cycloid_duration(np.zeros(6), v, a) == 0.0


def test_stop_is_continuous_and_within_limits():
    W = np.array([np.zeros(6), [0.001, 0.8, -0.6, 0.4, 0.2, -0.3]])
    traj = cycloid_trajectory(MODEL, W)
    for frac in (0.1, 0.3, 0.49, 0.7):
        t = frac * traj.duration
        stop = traj.stop_at(t, MODEL)
        q0, qd0, _ = traj.evaluate(np.array([t]))
        q1, qd1, _ = stop.evaluate(np.array([1e-12]))
        np.testing.assert_allclose(q1, q0, atol=1e-9)
        np.testing.assert_allclose(qd1, qd0, atol=1e-6)
        end_q, end_qd, _ = stop.evaluate(np.array([stop.duration]))
        np.testing.assert_allclose(end_qd, 0, atol=1e-9)
        # stays on the segment's line, before its end
        sline = (end_q[0] - W[0])[1] / (W[1] - W[0])[1]
        assert 0 < sline <= 1 + 1e-12
        np.testing.assert_allclose(end_q[0], W[0] + sline * (W[1] - W[0]), atol=1e-12)
        check_limits(MODEL, stop, 0.002)


def _naive(points):
    return np.array([configuration(MODEL, p, 1, (1, -1), 0.0, 0.0) for p in points])


def test_naive_pose_hits_at_least_two_obstacles_of_the_default_scene():
    d, where = min_clearance(MODEL, _naive(paper_circle(100)), DEFAULT)
    hit = {where[k][1] for k in range(len(d)) if d[k] < MODEL.clearance_margin}
    assert len(hit) >= 2 and np.sum(d < 0) >= 10


@pytest.mark.parametrize('n', [10, 20, 100])
def test_default_scene_circle_is_planned_collision_free(n):
    P = paper_circle(n)
    # avoidance is needed: the naive pose collides somewhere on this circle
    assert min_clearance(MODEL, _naive(P), DEFAULT)[0].min() < 0
    world = CollisionWorld(MODEL, DEFAULT)
    result = plan(world, np.zeros(6), P)
    traj = result.trajectory
    # the tip passes every via-point exactly at its via time
    q_via, qd_via, _ = traj.evaluate(result.via_times)
    np.testing.assert_allclose(tip_position(MODEL, q_via), P, atol=1e-9)
    np.testing.assert_allclose(qd_via, 0, atol=1e-9)
    # independent: every 10 ms sample, and 10x denser in between, keeps the margin
    t = np.arange(0, traj.duration + 1e-3, 1e-3)
    q, _, _ = traj.evaluate(t)
    d, _ = min_clearance(MODEL, q, DEFAULT)
    assert d.min() >= MODEL.clearance_margin, d.min()
    assert result.report.min_clearance_m >= d.min() - 1e-6
    check_limits(MODEL, traj, 0.005)
    r = result.report
    assert r.n_via == n and r.duration_s == pytest.approx(traj.duration)
    assert np.all(r.peak_velocity_fraction <= 1 + 1e-12) and np.all(r.peak_acceleration_fraction <= 1 + 1e-12)
    assert max(r.peak_velocity_fraction.max(), r.peak_acceleration_fraction.max()) == pytest.approx(1.0)


def test_impossible_scene_says_which_via_point_link_and_obstacle():
    world = CollisionWorld(MODEL, load_scene(scene_path('impossible')))
    with pytest.raises(PlanningError) as err:
        plan(world, np.zeros(6), paper_circle(10))
    e = err.value
    assert e.reason == 'blocked' and e.via_index == 0
    assert e.link.startswith('link_') and e.obstacle == 'scene/1 (wall)' and e.best_clearance_m < MODEL.clearance_margin


def test_blocked_branch_switches_to_the_other_plane_angle():
    # a ball at the distal end of link 2 for plane angle 0 blocks the whole branch +1
    ball = Obstacle(1, 'sphere', pose_from_xyz_rpy([MODEL.dh_a[1], 0.0, MODEL.dh_d[0]]), dims=[0.012])
    world = CollisionWorld(MODEL, [ball])
    start = np.array([0.0, -math.pi / 2, 0.0, 0.0, 0.0, 0.0])
    result = plan(world, start, np.array([[0.03, 0.0, 0.25]]))
    assert result.waypoints[-1][1] == pytest.approx(-math.pi)
    t = np.arange(0, result.trajectory.duration, 2e-3)
    d, _ = min_clearance(MODEL, result.trajectory.evaluate(t)[0], [ball])
    assert d.min() >= MODEL.clearance_margin


def test_colliding_segment_gets_an_intermediate_configuration():
    qa = np.array([0.0, -0.20479514502745522, -0.9365272365189814, -0.7140847772833282, 0.6593142148413937,
                   -0.6849911914864175])
    target = np.array([[0.03921779501359919, 0.10135190663708132, -0.11489994117618364]])
    ball = Obstacle(1, 'sphere', pose_from_xyz_rpy([0.09701955349690931, 0.06772711273122327, -0.12976018781045293]),
                    dims=[0.011168579715887637])
    world = CollisionWorld(MODEL, [ball])
    result = plan(world, qa, target)
    assert result.report.n_intermediate == 1 and len(result.waypoints) == 3
    t = np.arange(0, result.trajectory.duration, 1e-3)
    d, _ = min_clearance(MODEL, result.trajectory.evaluate(t)[0], [ball])
    assert d.min() >= MODEL.clearance_margin


@pytest.mark.parametrize('start, points, options, reason', [
    (np.zeros(6), np.array([[np.nan, 0.0, 0.1]]), PlannerOptions(), 'bad_request'),
    (np.zeros(6), np.zeros((0, 3)), PlannerOptions(), 'bad_request'),
    (np.array([0.0, 0.0, 3.0, 0.0, 0.0, 0.0]), paper_circle(3), PlannerOptions(), 'bad_request'),
    (np.zeros(6), paper_circle(3), PlannerOptions(insertion=1.0), 'bad_request'),
    (np.zeros(6), np.array([[1.0, 0.0, 0.1]]), PlannerOptions(), 'unreachable'),
])
def test_bad_requests_raise_with_reason(start, points, options, reason):
    with pytest.raises(PlanningError) as err:
        plan(CollisionWorld(MODEL, DEFAULT), start, points, options)
    assert err.value.reason == reason


def test_start_in_collision_is_reported():
    ball = Obstacle(1, 'sphere', pose_from_xyz_rpy([0.2, 0.0, 0.1]), dims=[0.01])
    with pytest.raises(PlanningError) as err:
        plan(CollisionWorld(MODEL, [ball]), np.zeros(6), paper_circle(3))
    assert err.value.reason == 'start_in_collision' and err.value.obstacle == 'scene/1'


def test_sample_times_stay_distinct_in_nanoseconds():
    from snake_msgs_bridge.trajectory import arrays_to_joint_trajectory, joint_trajectory_to_arrays
    W = np.array([np.zeros(6), [0.0, 0.4, 0.3, -0.2, 0.1, 0.2]])
    motion = cycloid_trajectory(MODEL, W)
    stop = motion.stop_at(motion.duration - 1e-10, MODEL)    # 0.1 ns before the end: already at rest
    assert not stop.pieces
    full = stop.then(cycloid_trajectory(MODEL, np.vstack([stop.end, np.zeros(6)])))
    # a piece boundary 1 ns after a grid time must not collide with it once rounded
    nearly = cycloid_trajectory(MODEL, np.vstack([np.zeros(6), W[1] * 1e-9 + np.array([0, 1e-9, 0, 0, 0, 0])]))
    for traj in (full, nearly.then(full)):
        s = traj.sample(0.01)
        msg = arrays_to_joint_trajectory(MODEL.joint_names, s.t, s.q, s.qd, s.qdd)
        back = joint_trajectory_to_arrays(msg, MODEL.joint_names)
        assert np.all(np.diff(back.times) > 0) and back.times[-1] == pytest.approx(traj.duration, abs=1e-9)
