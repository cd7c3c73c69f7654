"""
The compiled teleop path against the numpy reference (TeleopCore(compiled=False)).

The same random cycles (velocity, target and master modes; start poses at q = 0, near the joint
limits and near an obstacle, with the default scene or a sphere beside the arm) run through a
compiled and a numpy core: the same reasons, setpoints equal to 1e-12. The candidate checks
alone (teleop_checks.Checker.verify) on random candidates give the same failed check (every
kind occurs) and the same braking sequence. Tips checked with snake_description's FK.
"""
import numpy as np
import pytest
from snake_description import default_model
from snake_description.kinematics import joint_positions, tip_position
from snake_planner.collision import CollisionWorld
from snake_planner.obstacles import load_scene, Obstacle, scene_path
from snake_planner.teleop import TeleopConfig, TeleopCore
from snake_planner.teleop_checks import Checker, KINDS
from snake_planner.teleop_motions import Line

MODEL = default_model()
SCENE = load_scene(scene_path('default'))
DT_NS = 10_000_000


def sphere_beside(q, rng, gap):
    """Make a sphere `gap` m beyond the margin from a random link point of q (base_link)."""
    pts = joint_positions(MODEL, q)
    i = int(rng.integers(2, len(pts) - 1))
    point = pts[i] + rng.uniform(0.0, 1.0) * (pts[i + 1] - pts[i])
    away = rng.normal(size=3)
    away /= np.linalg.norm(away)
    radius = 0.004
    pose = np.eye(4)
    pose[:3, 3] = point + away * (MODEL.link_radius + MODEL.clearance_margin + gap + radius)
    return Obstacle(1, 'sphere', pose, dims=[radius])


def start_pose(kind, rng):
    lo, hi = MODEL.lower, MODEL.upper
    if kind == 'zero':
        return np.zeros(6)
    q = rng.uniform(lo + 0.2 * (hi - lo), hi - 0.2 * (hi - lo))
    if kind == 'limit':
        at = rng.random(6) < 0.5
        q[at] = np.where(rng.random(6) < 0.5, lo + 1e-4, hi - 1e-4)[at]
    return q


def commands(mode, rng, q0, cycles):
    """Return the commands of each cycle: (kind, value) lists, the same for both cores."""
    tip0 = tip_position(MODEL, q0)
    out = []
    v = rng.normal(size=3) * 0.01
    goal = tip0 + rng.normal(size=3) * 0.01
    m = rng.normal(size=3) * 0.1
    for k in range(cycles):
        cmds = []
        if mode == 'velocity':
            if k % 25 == 0:
                v = rng.normal(size=3) * 0.012
            if not 40 <= k < 55:                 # a gap: the timeout stop, then a restart
                cmds.append(('velocity', v.copy()))
        elif mode == 'target':
            if k in (0, 45):
                goal = tip0 + rng.normal(size=3) * (0.004 if k else 0.012)
                cmds.append(('target', goal.copy()))
        else:
            if k == 0:
                cmds.append(('clutch', True))
            if k == 60:
                cmds.append(('clutch', False))
            m = m + rng.normal(size=3) * 0.004
            cmds.append(('master', m.copy()))
        out.append(cmds)
    return out


def drive(core, q0, obstacles, cmds):
    core.set_joint_state(q0)
    core.set_obstacles(obstacles)
    steps, t = [], 10 ** 9
    for cycle in cmds:
        for kind, value in cycle:
            if kind == 'velocity':
                core.command_velocity(value, t)
            elif kind == 'target':
                core.command_target(value, t)
            elif kind == 'clutch':
                core.set_clutch(value, t)
            else:
                core.command_master(value, t)
        t += DT_NS
        steps += core.step(t)
    return steps


CASES = [(mode, pose, scene, seed)
         for seed, (mode, pose, scene) in enumerate(
             (m, p, s) for m in ('velocity', 'target', 'master')
             for p in ('zero', 'limit', 'random', 'obstacle')
             for s in ('default', 'beside'))]


@pytest.mark.parametrize('mode,pose,scene,seed', CASES)
def test_compiled_cycles_equal_the_numpy_reference(mode, pose, scene, seed):
    rng = np.random.default_rng(1500 + seed)
    q0 = start_pose('random' if pose == 'obstacle' else pose, rng)
    obstacles = SCENE
    if scene == 'beside' or pose == 'obstacle':
        obstacles = (sphere_beside(q0, rng, 0.0005 if pose == 'obstacle' else 0.003),)
    world = CollisionWorld(MODEL, obstacles)
    if world.clearance(q0[None]).distance[0] < MODEL.clearance_margin:
        obstacles = ()                           # a random pose inside the scene: free space
    cmds = commands(mode, rng, q0, 90)
    cfg = TeleopConfig.for_model(MODEL)
    fast = drive(TeleopCore(MODEL, cfg), q0, obstacles, cmds)
    ref = drive(TeleopCore(MODEL, cfg, compiled=False), q0, obstacles, cmds)
    assert [s.t_ns for s in fast] == [s.t_ns for s in ref]
    assert [s.reason for s in fast] == [s.reason for s in ref]
    assert len(fast) > 0
    for a, b in zip(fast, ref):
        np.testing.assert_allclose(a.q, b.q, rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(a.tip_velocity, b.tip_velocity, rtol=0.0, atol=1e-12)
        assert a.clearance == pytest.approx(b.clearance, abs=1e-9) or a.clearance == b.clearance
    tips = tip_position(MODEL, np.array([s.q for s in fast]))
    v = np.diff(tips, axis=0) / (DT_NS * 1e-9)
    np.testing.assert_allclose(v, np.array([s.tip_velocity for s in fast[1:]]), atol=1e-9)


def test_compiled_checks_equal_the_numpy_reference_for_every_kind():
    rng = np.random.default_rng(7)
    cfg = TeleopConfig.for_model(MODEL)
    dt = DT_NS * 1e-9
    seen = set()
    for obstacles in (SCENE, ()):
        fast = Checker(MODEL, cfg, CollisionWorld(MODEL, obstacles), dt)
        ref = Checker(MODEL, cfg, CollisionWorld(MODEL, obstacles, compiled=False), dt,
                      compiled=False)
        for trial in range(600):
            q = start_pose(('zero', 'limit', 'random')[trial % 3], rng)
            qd = rng.uniform(-1.0, 1.0, 6) * cfg.velocity_limit * rng.choice([0.0, 0.3, 1.0])
            scale = rng.choice([1e-4, 1e-3, 3e-3, 1e-2, 0.1, 2.0], p=[.25, .25, .2, .1, .1, .1])
            q_c = q + (qd * dt + rng.normal(size=6) * cfg.velocity_limit * dt * scale)
            line = None
            step = tip_position(MODEL, q_c) - tip_position(MODEL, q)
            if trial % 2 and np.linalg.norm(step) > 0.0:
                # the line of the step, tilted a little and moved sideways by up to 0.1 mm:
                # its plans keep it or not (PLAN_TOLERANCE 0.05 mm)
                u = step / np.linalg.norm(step) + rng.normal(size=3) * 0.05
                u /= np.linalg.norm(u)
                side = np.cross(u, rng.normal(size=3))
                side *= rng.uniform(0.0, 1e-4) / np.linalg.norm(side)
                line = Line(tip_position(MODEL, q) + side, u)
            plan_a, kind_a = fast.verify(q_c, q, qd, line)
            plan_b, kind_b = ref.verify(q_c, q, qd, line)
            assert kind_a == kind_b
            np.testing.assert_allclose(plan_a, plan_b, rtol=0.0, atol=1e-12)
            seen.add(kind_a)
            p = tip_position(MODEL, q_c)
            a, b = fast.project(q, p, 6), ref.project(q, p, 6)
            assert (a is None) == (b is None)
            if a is not None:
                np.testing.assert_allclose(a, b, rtol=0.0, atol=1e-12)
                np.testing.assert_allclose(tip_position(MODEL, a), p, atol=1e-11)
            np.testing.assert_allclose(fast.tips(q_c[None]), tip_position(MODEL, q_c)[None],
                                       rtol=0.0, atol=1e-15)
    assert seen == set(KINDS)


def test_fast_arguments_give_solve_s_answer():
    """IkSolver.fast_arguments: solve_fast's answer is solve's (what search_line relies on)."""
    from snake_kinematics import compiled, solve
    from snake_kinematics.solver import solver_of
    rng = np.random.default_rng(3)
    args = solver_of(MODEL).fast_arguments()
    found = 0
    for _ in range(200):
        seed = rng.uniform(MODEL.lower, MODEL.upper)
        p = tip_position(MODEL, np.clip(seed + rng.normal(size=6) * 0.05, MODEL.lower,
                                        MODEL.upper))
        q = np.empty(6)
        r = compiled.solve_fast(*args, p, seed, np.nan, q)
        if r[0] == compiled.FOUND:
            found += 1
            assert np.array_equal(q, solve(MODEL, p, seed=seed).q)
            np.testing.assert_allclose(tip_position(MODEL, q), p, atol=1e-9)
    assert found > 150
