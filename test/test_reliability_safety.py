"""
Safety invariants, checked by an engine that shares no code with the planner.

Safety invariants, checked by an engine that shares no code with the planner
(testkit/safety_oracle.py: pinocchio FK, coal pair by pair, finite differences).

First the checker itself: its FK and distances agree with hand values and with
analytic/dense-sampled distances, and it flags each kind of violation in a deliberately
bad sample set. Then 100 random scenes and via-point sets (200 with --full-counts:
./snake bench full_counts) go through the planner's real pipeline (markers -> bridge ->
planner obstacles -> plan -> JointTrajectory message -> bridge arrays) and every planned
sample must respect position, velocity and acceleration limits and the clearance margin.
Every other scene is re-timed with planner_node's 'smooth' profile
(snake_planner.smooth.timed_plan: one spline, at rest only at its ends) and its samples
checked the same way; a refused smoothing checks the per-via-point motion that planner_node
then streams. The 10 000-scene version is bench/safety_invariants.py.
"""
import os

import numpy as np
import pytest
from snake_description import default_model, frame_poses
from snake_msgs_bridge import topics
from snake_msgs_bridge.markers import marker_array_to_specs
from snake_msgs_bridge.trajectory import arrays_to_joint_trajectory, joint_trajectory_to_arrays
from snake_planner.collision import CollisionWorld
from snake_planner.obstacle_markers import obstacles_from_specs
from snake_planner.planning import plan, PlanningError
from snake_planner.smooth import timed_plan
from testkit.safety_oracle import random_scene, SafetyChecker, solids_from_markers
from visualization_msgs.msg import Marker

MODEL = default_model()
FULL_COUNTS = os.environ.get('SNAKE_FULL_COUNTS') == '1'   # ./snake bench full_counts
SCENES = 200 if FULL_COUNTS else 100


@pytest.fixture(scope='module')
def checker():
    return SafetyChecker(MODEL)


def sphere(center, radius, ns='t', oid=1):
    m = Marker(type=Marker.SPHERE, action=Marker.ADD, ns=ns, id=oid)
    m.header.frame_id = 'base_link'
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in center)
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = 2 * radius
    return m


def box(center, edges, oid=2):
    m = Marker(type=Marker.CUBE, action=Marker.ADD, ns='t', id=oid)
    m.header.frame_id = 'base_link'
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in center)
    m.pose.orientation.w = 1.0
    m.scale.x, m.scale.y, m.scale.z = (float(v) for v in edges)
    return m


def test_checker_fk_is_the_robot_of_robot_md(checker):
    np.testing.assert_allclose(checker.frame_origins(np.zeros(6))[0, -1], [0.320, 0.0, 0.100],
                               atol=1e-12)
    Q = np.random.default_rng(0).uniform(MODEL.lower, MODEL.upper, size=(50, 6))
    np.testing.assert_allclose(checker.frame_origins(Q), frame_poses(MODEL, Q)[:, :, :3, 3],
                               atol=1e-12)


def test_checker_distances_match_analytic_sphere_and_dense_box_distances(checker):
    rng = np.random.default_rng(1)
    Q = rng.uniform(MODEL.lower, MODEL.upper, size=(40, 6))
    frames = checker.frame_origins(Q)
    center, radius = np.array([0.15, 0.02, 0.12]), 0.015
    s = np.linspace(0, 1, 2001)[:, None]
    expected = []
    for origins in frames:
        pts = [a + s * (b - a) for a, b in zip(origins[:-1], origins[1:])]
        expected.append(min(
            np.linalg.norm(p - center, axis=1).min() for p in pts) - radius - MODEL.link_radius)
    got = checker.clearance(Q, solids_from_markers([sphere(center, radius)]), cap=np.inf)
    # dense-sampling resolution of a 64 mm link
    np.testing.assert_allclose(got, expected, atol=2e-6)

    lo, hi = np.array([0.12, -0.02, 0.09]), np.array([0.16, 0.03, 0.11])
    expected = []
    for origins in frames:
        pts = np.concatenate([a + s * (b - a) for a, b in zip(origins[:-1], origins[1:])])
        outside = np.maximum(np.maximum(lo - pts, pts - hi), 0.0)
        inside = np.minimum(pts - lo, hi - pts).min(axis=1)
        d = np.where(np.any(outside > 0, axis=1), np.linalg.norm(outside, axis=1), -inside)
        expected.append(d.min() - MODEL.link_radius)
    got = checker.clearance(Q, solids_from_markers([box((lo + hi) / 2, hi - lo)]), cap=np.inf)
    far = np.array(expected) > 0.0
    assert far.sum() > 10
    np.testing.assert_allclose(got[far], np.array(expected)[far], atol=2e-6)


def cycloid_samples(q0, q1, T, n=400):
    t = np.linspace(0.0, T, n)
    tau = t / T
    s = tau - np.sin(2 * np.pi * tau) / (2 * np.pi)
    return t, q0 + s[:, None] * (q1 - q0)


def test_checker_passes_a_motion_at_its_limits_and_flags_every_kind_of_violation(checker):
    q0, q1 = np.zeros(6), np.array([0.0, 0.6, -0.5, 0.4, 0.3, -0.2])
    dq = np.abs(q1 - q0)
    T = max(np.max(2 * dq / MODEL.velocity_limit),
            np.max(np.sqrt(2 * np.pi * dq / MODEL.acceleration_limit)))
    t, Q = cycloid_samples(q0, q1, T)
    assert checker.check(t, Q).ok, 'a cycloid exactly at its limits is safe'
    assert 'acceleration' in checker.check(*cycloid_samples(q0, q1, 0.97 * T)).kinds()

    bad = Q.copy()
    bad[100, 2] = MODEL.upper[2] + 1e-6
    assert 'position' in checker.check(t, bad).kinds()
    jump = Q.copy()
    jump[200:, 3] += 0.01                                    # a 10 mrad step between two samples
    assert {'velocity', 'acceleration'} <= checker.check(t, jump).kinds()
    kink = Q.copy()
    # a velocity change of 0.5 rad/s in one step
    kink[300:, 4] += (t[300:] - t[300]) * 0.5
    kinds = checker.check(t, kink).kinds()
    assert 'acceleration' in kinds and 'velocity' not in kinds

    tip = checker.frame_origins(Q[250])[0, -1]
    # 1 mm from the last link
    near = sphere(tip + [0.0, 0.0, MODEL.link_radius + 0.005 + 0.001], 0.005)
    report = checker.check(t, Q, solids_from_markers([near]))
    assert 'clearance' in report.kinds() and 0.0 < report.min_clearance < MODEL.clearance_margin
    clear = sphere(tip + [0.0, 0.0, MODEL.link_radius + 0.005 + 0.1], 0.005)
    assert checker.check(t, Q, solids_from_markers([clear])).ok


def test_random_scene_obstacles_are_clear_of_the_start_and_match_the_planner_reading(checker):
    rng = np.random.default_rng(2)
    markers, via = random_scene(rng, checker, np.zeros(6))
    specs, rejected = marker_array_to_specs(markers, topics.BASE_FRAME)
    assert not rejected and len(specs) == len(markers.markers)
    world = CollisionWorld(MODEL, obstacles_from_specs(specs))
    Q = rng.uniform(MODEL.lower, MODEL.upper, size=(200, 6))
    ours = checker.clearance(Q, solids_from_markers(markers), cap=np.inf)
    theirs = world.clearance(Q).distance
    near = ours < 0.01
    assert near.sum() > 5
    np.testing.assert_allclose(ours[near], theirs[near], atol=1e-6)
    assert via.shape == (3, 3)


def test_planned_samples_keep_limits_and_clearance_over_random_scenes(checker):
    rng = np.random.default_rng(20260612)
    planned = failed = samples = 0
    profiles = {'stop_at_via_points': 0, 'smooth': 0, 'smooth refused': 0}
    min_clearance = np.inf
    for scene in range(SCENES):
        q_start = np.zeros(6)
        markers, via = random_scene(rng, checker, q_start, n_obstacles=int(rng.integers(1, 4)),
                                    n_via=int(rng.integers(1, 3)))
        specs, rejected = marker_array_to_specs(markers, topics.BASE_FRAME)
        assert not rejected
        world = CollisionWorld(MODEL, obstacles_from_specs(specs))
        try:
            result = plan(world, q_start, via)
        except PlanningError:
            failed += 1
            continue
        planned += 1
        timed = timed_plan(world, result, 'smooth' if scene % 2 else 'stop_at_via_points')
        profiles['smooth refused' if timed.refused else timed.profile] += 1
        st = timed.trajectory.sample(0.01)
        msg = arrays_to_joint_trajectory(MODEL.joint_names, st.t, st.q, st.qd, st.qdd,
                                         stamp_ns=scene)
        arrays = joint_trajectory_to_arrays(msg, MODEL.joint_names)    # what a subscriber receives
        report = checker.check(arrays.times, arrays.positions, solids_from_markers(markers))
        assert report.ok, f'scene {scene} ({timed.profile}): {report.violations[:5]}'
        reached = checker.frame_origins(arrays.positions[-1])[0, -1]
        np.testing.assert_allclose(reached, via[-1], atol=1e-6)
        samples += report.samples
        min_clearance = min(min_clearance, report.min_clearance)
    print(f'{SCENES} scenes: {planned} planned, {failed} refused ({profiles}); {samples} samples '
          f'checked, min clearance {min_clearance * 1e3:.3f} mm, 0 violations')
    assert planned >= SCENES // 2
    assert profiles['smooth'] >= planned // 4, 'most re-timed scenes must really be smooth'
    assert min_clearance < MODEL.clearance_margin + 0.002, ('the scenes must put obstacles close '
                                                            'to the motions')
