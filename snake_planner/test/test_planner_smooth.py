"""
One smooth motion through the planner's via configurations, checked independently.

One smooth motion through the planner's via configurations (snake_planner.smooth), checked
independently: limits by finite differences of re-sampled positions (planner_checks), the clearance
by coal's plain pairwise loop on the description's FK (planner_checks) at ten times the module's
own sample density (every swept chord cut into ten), the via-points by the description's FK.
"""
import numpy as np
from planner_checks import check_limits, min_clearance
import pytest
from snake_description import default_model, tip_position
from snake_description.paths import paper_circle
from snake_planner.collision import CollisionWorld
from snake_planner.obstacles import load_scene, Obstacle, pose_from_xyz_rpy, scene_path
from snake_planner.planning import plan
from snake_planner.smooth import (chord_parameters, rest_is_clear, smooth_plan, smooth_trajectory,
                                  SmoothError, SmoothTrajectory, then)
from snake_planner.timing import Trajectory

MODEL = default_model()
DEFAULT = load_scene(scene_path('default'))
WORLD = CollisionWorld(MODEL, DEFAULT)
CASES = (10, 20, 100)


@pytest.fixture(scope='module')
def smoothed():
    """Return (plan, smooth trajectory, via_times, report) for `n` circle points from q = 0."""
    out = {}
    for n in CASES:
        result = plan(WORLD, np.zeros(MODEL.n_joints), paper_circle(n))
        out[n] = (result,) + smooth_plan(WORLD, result)
    return out


def full_speed_bound(W: np.ndarray) -> float:
    """
    No motion through the configurations W in order is shorter (s).

    Every joint covers at least each |dq_j| at no more than its velocity limit.
    """
    return float(np.sum(np.max(np.abs(np.diff(W, axis=0)) / MODEL.velocity_limit, axis=1)))


@pytest.mark.parametrize('n', CASES)
def test_passes_every_waypoint_without_stopping_and_rests_at_the_ends(smoothed, n):
    result, traj, via_times, _ = smoothed[n]
    q, qd, qdd = traj.evaluate(via_times)
    np.testing.assert_allclose(q, result.waypoints[result.via_index], atol=1e-9, rtol=0)
    np.testing.assert_allclose(tip_position(MODEL, q), paper_circle(n), atol=1e-9, rtol=0)
    np.testing.assert_allclose(traj.evaluate(np.array([0.0]))[0][0], result.waypoints[0],
                               atol=1e-12)
    np.testing.assert_allclose(traj.end, result.waypoints[-1], atol=1e-12)
    assert np.all(np.diff(via_times) > 0) and 0 < via_times[0] and via_times[-1] == traj.duration
    # in motion at every via-point but the last, and in between (the per-segment plan stops)
    assert np.all(np.max(np.abs(qd[:-1]) / MODEL.velocity_limit, axis=1) > 0.01)
    t = np.linspace(0.0, traj.duration, 4001)[1:-1]
    assert np.min(np.max(np.abs(traj.evaluate(t)[1]) / MODEL.velocity_limit, axis=1)) > 0.0
    _, end_qd, end_qdd = traj.evaluate(np.array([0.0, traj.duration]))
    np.testing.assert_allclose(end_qd, 0, atol=1e-12)
    np.testing.assert_allclose(end_qdd, 0, atol=1e-9)
    # ... and smoothly into rest: just inside both ends speed and acceleration are tiny
    _, qd_in, qdd_in = traj.evaluate(np.array([1e-6, traj.duration - 1e-6]))
    assert np.all(np.abs(qd_in) < 1e-6) and np.all(np.abs(qdd_in) < 1e-3)


@pytest.mark.parametrize('n', CASES)
def test_limits_hold_by_finite_differences_and_the_duration_is_tight(smoothed, n):
    result, traj, via_times, report = smoothed[n]
    vel, acc = check_limits(MODEL, traj, 1e-3)
    # the shortest duration: a limit is (almost) reached, and 3 % faster breaks one
    assert max(vel, acc) > 0.97
    faster = SmoothTrajectory.whole(MODEL.joint_names, traj.curve, 0.97 * traj.duration)
    with pytest.raises(AssertionError):
        check_limits(MODEL, faster, 1e-3)
    assert (np.all(report.peak_velocity_fraction <= 1.0)
            and np.all(report.peak_acceleration_fraction <= 1.0))
    # the module's own derivatives agree with finite differences of its positions
    t = np.linspace(0.0, traj.duration, 20001)
    q, qd, qdd = traj.evaluate(t)
    np.testing.assert_allclose(np.gradient(q, t, axis=0)[1:-1], qd[1:-1],
                               atol=1e-3 * MODEL.velocity_limit.max())
    per_segment = result.via_times[-1] - result.via_times[0]
    smooth = via_times[-1] - via_times[0]
    bound = full_speed_bound(result.waypoints[result.via_index])
    print(f'\nn={n:3d}  first to last via-point: per-segment {per_segment:.3f} s, smooth '
          f'{smooth:.3f} s, full-speed bound {bound:.3f} s | whole motion from q=0: per-segment '
          f'{result.trajectory.duration:.3f} s, smooth {traj.duration:.3f} s | min clearance '
          f'{report.min_clearance_m * 1e3:.2f} mm ({report.min_clearance_link}, '
          f'{report.min_clearance_obstacle}); {report.chords} chords, {report.inserted} knots '
          f'inserted; built in {report.build_time_s * 1e3:.0f} ms')
    assert bound < smooth < per_segment
    assert traj.duration < result.trajectory.duration


@pytest.mark.parametrize('n', CASES)
def test_collision_free_by_an_independent_dense_pair_loop(smoothed, n):
    _, traj, _, report = smoothed[n]
    # the module's own samples
    coarse = chord_parameters(WORLD, traj.curve, report.deviation_m)
    assert coarse.size == report.chords + 1
    u = np.concatenate([
        np.linspace(a, b, 11)[:-1] for a, b in zip(coarse[:-1], coarse[1:])] + [[1.0]])
    dist, _ = min_clearance(MODEL, traj.curve(u), DEFAULT)
    assert dist.min() >= WORLD.margin, dist.min()
    assert report.min_clearance_m >= WORLD.margin
    print(f'\nn={n:3d}  independent min clearance over {u.size} curve samples: '
          f'{dist.min() * 1e3:.2f} mm')


def test_a_curve_leaving_the_position_limits_is_refused():
    W = np.zeros((4, MODEL.n_joints))
    W[1:3, 2] = MODEL.upper[2] - 0.006            # a flat top just below the bend_1 limit
    W[:, 3] = [0.0, 0.3, 0.6, 0.9]
    with pytest.raises(SmoothError) as e:
        smooth_trajectory(MODEL, W)
    assert e.value.reason == 'position_limits' and e.value.joint == 2 and e.value.interval == 1
    with pytest.raises(SmoothError) as e:
        smooth_trajectory(MODEL, W[:1])
    assert e.value.reason == 'too_few_waypoints'


def test_a_curve_breaking_the_margin_is_detected_and_refused(smoothed):
    result, traj, via_times, _ = smoothed[10]
    # a 3 mm ball on the tip's path at the middle of the motion (between via-points)
    t_mid = 0.5 * (via_times[4] + via_times[5])
    tip = tip_position(MODEL, traj.evaluate(np.array([t_mid]))[0][0])
    ball = Obstacle(99, 'sphere', pose_from_xyz_rpy(tip), dims=[0.003], name='ball')
    scene = DEFAULT + (ball,)
    dist, _ = min_clearance(MODEL, traj.evaluate(np.array([t_mid]))[0], scene)
    assert dist[0] < 0                            # the independent check agrees: it penetrates
    with pytest.raises(SmoothError) as e:
        smooth_plan(CollisionWorld(MODEL, scene), result, max_reshapes=2)
    assert (e.value.reason == 'collision' and e.value.obstacle.endswith('(ball)')
            and e.value.distance_m < 0.002)


def test_speed_scale_keeps_within_the_scaled_limits(smoothed):
    result = smoothed[10][0]
    full = smooth_trajectory(MODEL, result.waypoints)
    half = smooth_trajectory(MODEL, result.waypoints, speed_scale=0.5)
    vel, acc = check_limits(MODEL, half, 1e-3)
    assert max(vel, acc) <= 0.5 + 1e-9
    assert full.duration < half.duration
    with pytest.raises(ValueError):
        smooth_trajectory(MODEL, result.waypoints, speed_scale=0.0)


@pytest.mark.parametrize('n', (10, 100))
def test_stop_at_comes_to_rest_on_the_curve_within_limits(smoothed, n):
    _, traj, _, _ = smoothed[n]
    u_grid = np.linspace(0.0, 1.0, 200001)
    Q_grid = traj.curve(u_grid)
    shorter = 0
    for frac in (0.02, 0.2, 0.35, 0.5, 0.65, 0.8, 0.98):
        t = frac * traj.duration
        stop = traj.stop_at(t, MODEL)
        q0, qd0, _ = traj.evaluate(np.array([t]))
        q1, qd1, _ = stop.evaluate(np.array([0.0]))
        np.testing.assert_allclose(q1, q0, atol=1e-9)
        q1, qd1, _ = stop.evaluate(np.array([1e-9]))
        np.testing.assert_allclose(qd1, qd0, atol=1e-6)
        _, end_qd, _ = stop.evaluate(np.array([stop.duration]))
        np.testing.assert_allclose(end_qd, 0, atol=1e-12)
        check_limits(MODEL, stop, min(1e-3, stop.duration / 100))
        # it stays on the curve, ahead of where it was (the swept-clear geometry)
        Q = stop.evaluate(np.linspace(0.0, stop.duration, 50))[0]
        near = np.argmin(np.linalg.norm(Q[:, None, :] - Q_grid[None, ::100], axis=2), axis=1) * 100
        assert np.all(np.diff(near) >= -100)
        u_now = u_grid[np.argmin(np.linalg.norm(Q_grid - q0, axis=1))]
        assert u_grid[near[-1]] >= u_now - 1e-3
        assert np.min(
            np.linalg.norm(Q_grid[:, None, :] - Q[None, [0, -1], :], axis=2), axis=0).max() < 1e-4
        shorter += stop.duration < traj.duration - t - 1e-9
    assert shorter >= 4                             # mid-course, it really stops early
    for t in (-1.0, 0.0, traj.duration, traj.duration + 1.0):   # at rest: nothing to stop
        rest = traj.stop_at(t, MODEL)
        assert not rest.pieces and rest.duration == 0.0
        np.testing.assert_allclose(rest.end, traj.evaluate(np.array([t]))[0][0], atol=0)


def test_chain_of_a_stop_and_a_new_smooth_motion_is_continuous_and_within_limits(smoothed):
    _, traj, _, _ = smoothed[20]
    t = 0.4 * traj.duration
    stop = traj.stop_at(t, MODEL)
    new = plan(WORLD, stop.end, paper_circle(10)[::-1])
    motion = then(stop, smooth_plan(WORLD, new)[0])
    assert motion.duration == pytest.approx(stop.duration + motion.second.duration)
    q_a, qd_a, _ = traj.evaluate(np.array([t]))
    q_b, qd_b, _ = motion.evaluate(np.array([1e-9]))
    np.testing.assert_allclose(q_b, q_a, atol=1e-8)
    np.testing.assert_allclose(qd_b, qd_a, atol=1e-6)
    d = stop.duration
    q, qd, _ = motion.evaluate(np.array([d - 1e-9, d + 1e-9]))
    np.testing.assert_allclose(q[0], q[1], atol=1e-8)
    np.testing.assert_allclose(qd, 0, atol=1e-6)
    check_limits(MODEL, motion, 1e-3)
    sampled = motion.sample(0.01)
    assert sampled.t[-1] == pytest.approx(motion.duration) and np.all(np.diff(sampled.t) > 0)
    np.testing.assert_allclose(motion.end, new.waypoints[-1], atol=1e-12)
    # a stop of the chain during its second part is the second part's stop
    assert motion.stop_at(d + 0.3, MODEL).duration > 0
    # from rest (planner_node's prefix without pieces) the chain is the smooth motion itself
    from_rest = then(Trajectory(MODEL.joint_names, traj.start, []), traj)
    t = np.linspace(-0.1, traj.duration + 0.1, 777)
    for a, b in zip(from_rest.evaluate(t), traj.evaluate(t)):
        np.testing.assert_array_equal(a, b)
    # straight-line plans keep Trajectory.then
    assert isinstance(then(new.trajectory, new.trajectory), type(new.trajectory))


def test_rest_is_clear_sees_a_new_obstacle_ahead_and_not_behind(smoothed):
    result, traj, via_times, _ = smoothed[10]
    t_mid = 0.5 * (via_times[4] + via_times[5])
    tip = tip_position(MODEL, traj.evaluate(np.array([t_mid]))[0][0])
    world = CollisionWorld(MODEL, DEFAULT + (Obstacle(99, 'sphere', pose_from_xyz_rpy(tip),
                                                      dims=[0.003]),))
    assert rest_is_clear(WORLD, traj, 0.0)
    assert not rest_is_clear(world, traj, 0.0)
    assert rest_is_clear(world, traj, via_times[7])
    assert not rest_is_clear(world, then(result.trajectory.stop_at(0.1, MODEL), traj), 0.0)
    assert rest_is_clear(world, result.trajectory, result.via_times[7])


def test_sample_times_merge_marks_closer_than_a_nanosecond_apart():
    from snake_planner.smooth import sample_times
    from snake_planner.timing import MIN_SPACING
    t = sample_times(1.0, 0.01, np.array([0.0, 0.5, 0.5 + 1e-10, 0.7, 1.0 - 5e-10, 1.0]))
    assert t[0] == 0.0 and t[-1] == 1.0
    assert np.all(np.diff(t) >= MIN_SPACING)
    ns = np.round(t * 1e9).astype(np.int64)
    assert np.all(np.diff(ns) > 0), 'whole nanoseconds stay increasing'
