"""
Planner benchmark.

Planning time per via-point on the paper circle (n = 10, 20, 100) without obstacles (IK only, and
the planner on the empty scene) and with avoidance (the planner on the default and cluttered
scenes, and a greedy per-point baseline as the paper does it), ours (the compiled clearance, family
sampling and edge costs) beside numpy-ours (the same planner on CollisionWorld(compiled=False),
IkFamily.configurations and numpy edge costs: numpy + coal) in the same run, the full-robot
clearance check (FK included) against numpy-ours, a naive numpy FK + pairwise loop and
python-fcl's broadphase, and the clearance achieved. Prints one table; never asserts.

    ./snake bench planner [--repeats 5]
"""
from __future__ import annotations

import argparse
import contextlib
import time

import coal
import fcl
import numpy as np
from snake_description import default_model, frame_poses
from snake_description.paths import paper_circle
from snake_kinematics import IkSolver
from snake_kinematics.geometric import ik_family, solve
from snake_msgs_bridge.testing.machine import describe
from snake_planner import planning
from snake_planner.collision import coal_geometry, CollisionWorld
from snake_planner.obstacles import load_scene, scene_path
from snake_planner.planning import plan, PlannerOptions, PlanningError
from snake_planner.timing import cycloid_trajectory

# The paper's Section 4.4 (MATLAB, Intel Core i3 2.4 GHz), s per move.
PAPER_WITHOUT = (0.019, 0.008)
PAPER_WITH = (3.576, 1.688)


def timed(fn, repeats):
    """
    Time fn() over repeats runs, after one warm-up run.

    Return (mean, std, min, least CPU) seconds of fn() and the last result: wall-clock
    times, and the least CPU time of the calling thread over the runs (time.thread_time: the
    work itself, without the time the shared machine gave to other processes).
    """
    fn()
    times, cpu, out = [], [], None
    for _ in range(repeats):
        t, c = time.perf_counter(), time.thread_time()
        out = fn()
        times.append(time.perf_counter() - t)
        cpu.append(time.thread_time() - c)
    return (float(np.mean(times)), float(np.std(times)), float(np.min(times)),
            float(np.min(cpu))), out


def best(fn, repeats):
    """(fastest of repeats runs in s, last result): the least disturbed run on a shared machine."""
    fn()
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return float(np.min(times)), out


def greedy(world, q0, P, n_h=12):
    """
    Plan with the paper's greedy scheme.

    Per via-point, the clear IK candidate closest to the previous configuration (no look-ahead);
    the sweep must be clear or the move fails.
    """
    model = world.model
    w = 1.0 / model.velocity_limit ** 2
    q, W = q0, [q0]
    for p in P:
        Q = ik_family(model, p, insertion=q0[0]).configurations(n_h).q
        d = world.clearance(Q, cap=world.margin + 0.01).distance
        Q = Q[d >= world.margin]
        for j in np.argsort(((Q - q) ** 2 * w).sum(axis=1)):
            if world.sweep(q, Q[j]).ok:
                q = Q[j]
                break
        else:
            return None
        W.append(q)
    return cycloid_trajectory(model, np.array(W))


@contextlib.contextmanager
def numpy_paths():
    """Run the planner on its numpy + coal reference paths inside the block (numpy-ours)."""
    reference = IkSolver(default_model(), compiled=False)
    saved = planning.family_samples, planning.family_samples_many, planning.edge_costs
    planning.family_samples = lambda model, p, insertion, n_h: (
        reference.family(p, insertion=insertion).configurations(n_h))
    planning.family_samples_many = lambda model, P, insertion, n_h: (
        reference.family_samples_many(P, insertion=insertion, n_h=n_h))
    planning.edge_costs = planning.edge_costs_numpy
    try:
        yield
    finally:
        planning.family_samples, planning.family_samples_many, planning.edge_costs = saved


def planning_rows(model, repeats):
    rows = []
    scenes = {name: load_scene(scene_path(name)) for name in ('empty', 'default', 'cluttered')}
    for n in (10, 20, 100):
        P = paper_circle(n)
        q0 = np.zeros(model.n_joints)

        def ik_only():
            seed = q0
            for p in P:
                seed = solve(model, p, seed=seed, insertion=0.0).q

        t, _ = timed(ik_only, repeats)
        rows.append((f'n={n:<3} IK only (no obstacles), per via-point', t, n, '', '', ''))
        for name, obstacles in scenes.items():
            world = CollisionWorld(model, obstacles)
            t, result = timed(lambda: plan(world, q0, P, PlannerOptions()), repeats)
            r = result.report
            clear = f'{r.min_clearance_m * 1e3:.2f}' if np.isfinite(r.min_clearance_m) else 'inf'
            rows.append((f'n={n:<3} planner, {name} scene, per via-point', t, n, clear,
                         f'{r.duration_s:.2f}', f'{r.n_intermediate}'))
            if name == 'empty':
                continue
            world_ref = CollisionWorld(model, obstacles, compiled=False)
            with numpy_paths():
                t, result = timed(lambda: plan(world_ref, q0, P, PlannerOptions()), repeats)
            r = result.report
            rows.append((f'n={n:<3}   numpy-ours (numpy + coal), {name}', t, n,
                         f'{r.min_clearance_m * 1e3:.2f}', f'{r.duration_s:.2f}',
                         f'{r.n_intermediate}'))
        world = CollisionWorld(model, scenes['default'])
        t, traj = timed(lambda: greedy(world, q0, P), repeats)
        if traj is None:
            rows.append((f'n={n:<3} greedy per point (paper-style), default', t, n, 'failed', '',
                         ''))
        else:
            samples = np.arange(0, traj.duration, 1e-3)
            clear = world.clearance(traj.evaluate(samples)[0]).distance.min()
            rows.append((f'n={n:<3} greedy per point (paper-style), default', t, n,
                         f'{clear * 1e3:.2f}', f'{traj.duration:.2f}', '0'))
    return rows


def clearance_rows(model, repeats):
    """
    Time the full-robot clearance check on IK candidates of the circle.

    Full-robot check (6 capsules x 5 obstacles of the default scene, FK included) on IK candidates
    of the circle, i.e. configurations near the obstacles.
    """
    obstacles = load_scene(scene_path('default'))
    world = CollisionWorld(model, obstacles)
    Q = np.vstack([ik_family(model, p, insertion=0.0).configurations(12).q
                   for p in paper_circle(20)])
    K = Q.shape[0]
    rows = []
    ref = CollisionWorld(model, obstacles, compiled=False)
    sub = Q[:200]
    for name, w in (('ours', world), ('numpy-ours', ref)):
        sec, exact = best(lambda: w.clearance(Q), repeats)
        rows.append((f'{name}, batch of {K}, exact', sec / K))
        sec, _ = best(lambda: w.clearance(Q, cap=w.margin + 0.01), repeats)
        rows.append((f'{name}, batch of {K}, exact below 12 mm (planner)', sec / K))
        sec, _ = best(lambda: [w.clearance(q[None]) for q in sub], repeats)
        rows.append((f'{name}, one configuration per call', sec / len(sub)))
    exact = world.clearance(Q)

    geoms = [coal_geometry(o) for o in obstacles]
    poses = [coal.Transform3s(o.pose[:3, :3], o.pose[:3, 3]) for o in obstacles]
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    req.gjk_tolerance = 1e-9

    def naive():
        out = np.empty(len(sub))
        for k, q in enumerate(sub):
            P = frame_poses(model, q)[:, :3, 3]
            best = np.inf
            for i in range(model.n_joints):
                a, b = P[i], P[i + 1]
                u = (b - a) / np.linalg.norm(b - a)
                x = np.cross(u, [1.0, 0, 0] if abs(u[0]) < 0.9 else [0, 1.0, 0])
                x /= np.linalg.norm(x)
                T = coal.Transform3s(np.column_stack([x, np.cross(u, x), u]), 0.5 * (a + b))
                cap = coal.Capsule(model.link_radius, float(np.linalg.norm(b - a)))
                for g, pose in zip(geoms, poses):
                    res.clear()
                    best = min(best, coal.distance(cap, T, g, pose, req, res))
            out[k] = best
        return out

    sec, ref = best(naive, max(1, repeats // 2))
    rows.append(('naive: numpy 4x4 FK + coal loop over all 30 pairs', sec / len(sub)))
    err = float(np.max(np.abs(ref - exact.distance[:len(sub)])))

    fcl_obstacles = []
    for o in obstacles:
        if o.kind == 'sphere':
            g = fcl.Sphere(float(o.dims[0]))
        elif o.kind == 'box':
            g = fcl.Box(*(float(v) for v in o.dims))
        elif o.kind == 'cylinder':
            g = fcl.Cylinder(float(o.dims[0]), float(o.dims[1]))
        else:
            faces = np.hstack([
                np.full((len(o.faces), 1), 3), o.faces]).astype(np.int64).reshape(-1)
            g = fcl.Convex(np.ascontiguousarray(o.vertices), len(o.faces), faces)
        fcl_obstacles.append(fcl.CollisionObject(g, fcl.Transform(o.pose[:3, :3], o.pose[:3, 3])))
    scene_manager = fcl.DynamicAABBTreeCollisionManager()
    scene_manager.registerObjects(fcl_obstacles)
    scene_manager.setup()
    from snake_planner.collision import link_segments, z_to_axis_rotations
    A, B = link_segments(model, sub)
    links = [fcl.CollisionObject(fcl.Capsule(model.link_radius,
                                             float(np.linalg.norm(B[0, i] - A[0, i]))),
                                 fcl.Transform()) for i in range(model.n_joints)]
    robot_manager = fcl.DynamicAABBTreeCollisionManager()
    robot_manager.registerObjects(links)
    robot_manager.setup()

    def broadphase_only(k):
        data = fcl.DistanceData(fcl.DistanceRequest(enable_signed_distance=True))
        robot_manager.distance(scene_manager, data, fcl.defaultDistanceCallback)
        return data.result.min_distance

    def with_fk():
        out = np.empty(len(sub))
        A, B = link_segments(model, sub)
        R = z_to_axis_rotations((B - A) / np.linalg.norm(B - A, axis=2, keepdims=True))
        for k in range(len(sub)):
            for i, obj in enumerate(links):
                obj.setTransform(fcl.Transform(R[k, i], 0.5 * (A[k, i] + B[k, i])))
            robot_manager.update()
            out[k] = broadphase_only(k)
        return out

    sec, fcl_d = best(with_fk, repeats)
    rows.append(('python-fcl broadphase (DynamicAABBTree) + our FK', sec / len(sub)))
    sec, _ = best(lambda: [broadphase_only(k) for k in range(len(sub))], repeats)
    rows.append(('python-fcl broadphase query alone (peer: ~9 µs)', sec / len(sub)))
    fcl_err = (float(np.min(fcl_d - ref)), float(np.max(fcl_d - ref)))
    return rows, err, fcl_err, K


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--repeats', type=int, default=5,
                        help='runs per measurement (mean and std)')
    args = parser.parse_args(argv)
    model = default_model()
    rows = planning_rows(model, args.repeats)
    crows, err, fcl_err, K = clearance_rows(model, args.repeats)
    print(f'machine: {describe()}')
    print()
    print(f'| {"planning on the paper circle (start q = 0)":<52} | {"ms / via-point":>16} | '
          f'{"best":>6} | {"cpu":>6} | {"min clear. mm":>13} | {"motion s":>8} | '
          f'{"interm.":>7} |')
    print(f'|{"-" * 54}|{"-" * 18}|{"-" * 8}|{"-" * 8}|{"-" * 15}|{"-" * 10}|{"-" * 9}|')
    print(f'| {"paper: without avoidance (MATLAB, i3 2.4 GHz)":<52} | '
          f'{f"{PAPER_WITHOUT[0] * 1e3:.0f} ± {PAPER_WITHOUT[1] * 1e3:.0f}":>16} | {"":>6} | '
          f'{"":>6} | {"":>13} | {"0.623":>8} | {"":>7} |')
    print(f'| {"paper: with avoidance":<52} | '
          f'{f"{PAPER_WITH[0] * 1e3:.0f} ± {PAPER_WITH[1] * 1e3:.0f}":>16} | {"":>6} | {"":>6} '
          f'| {"":>13} | {"":>8} | {"":>7} |')
    for name, (mean, std, low, cpu), n, clear, dur, mid in rows:
        print(f'| {name:<52} | {f"{mean / n * 1e3:.3f} ± {std / n * 1e3:.3f}":>16} | '
              f'{low / n * 1e3:>6.3f} | {cpu / n * 1e3:>6.3f} | {clear:>13} | {dur:>8} '
              f'| {mid:>7} |')
    print(f'| {"target with avoidance (default scene)":<52} | {"<= 0.3":>16} | {"":>6} | '
          f'{"":>6} | {">= 2.00":>13} | {"":>8} | {"":>7} |')
    print()
    print(f'| {"full-robot clearance check incl. FK, best of runs":<52} | {"µs / config":>16} |')
    print(f'|{"-" * 54}|{"-" * 18}|')
    for name, sec in crows:
        print(f'| {name:<52} | {sec * 1e6:>16.2f} |')
    print(f'| {"target":<52} | {"<= 20":>16} |')
    print()
    print(f'{K} configurations (IK candidates of the 20-point circle); max |ours - naive coal '
          f'loop| = {err:.2e} m; python-fcl - naive coal loop in [{fcl_err[0]:.2e}, '
          f'{fcl_err[1]:.2e}] m')
    print('motion s: limit-respecting duration (2 rad/s, 10 rad/s^2); the paper times a fixed '
          '0.623 s profile.  ')
    print('ms / via-point: wall clock, mean ± std and best of the runs; cpu: the least CPU time '
          'of the planning thread over the runs (without the time the shared cores spent on '
          'other processes).')
    return 0


if __name__ == '__main__':
    try:
        raise SystemExit(main())
    except PlanningError as e:
        raise SystemExit(f'planning failed: {e}')
