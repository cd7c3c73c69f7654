"""Safety invariants, long version: random scenes and via-point sets (default 10 000)
through the planner's real pipeline (markers -> bridge -> planner obstacles -> plan ->
JointTrajectory message -> bridge arrays), every planned sample checked by the independent
checker of testkit/safety_oracle.py (pinocchio FK, coal pair by pair, finite differences):
position, velocity and acceleration limits and the clearance margin. Prints the counts,
the violations by kind, the closest approach and the machine. Never asserts.

    ./snake bench safety_invariants [--scenes 10000] [--seed 20261212] [--dt 0.01]

SIGINT or SIGTERM ends a long run early with the table of the scenes done.
"""
from __future__ import annotations

import argparse
from collections import Counter
import signal
import time

import numpy as np
from snake_description import default_model
from snake_msgs_bridge import topics
from snake_msgs_bridge.markers import marker_array_to_specs
from snake_msgs_bridge.testing.machine import describe
from snake_msgs_bridge.trajectory import arrays_to_joint_trajectory, joint_trajectory_to_arrays
from snake_planner.collision import CollisionWorld
from snake_planner.obstacle_markers import obstacles_from_specs
from snake_planner.planning import plan, PlanningError
from testkit.safety_oracle import random_scene, SafetyChecker, solids_from_markers


class Tally:
    """What the run found so far."""

    def __init__(self):
        self.scenes = self.planned = self.samples = self.pairs = 0
        self.refused, self.violations, self.worst = Counter(), Counter(), []
        self.min_clearance, self.plan_s, self.check_s = np.inf, 0.0, 0.0


def run_scene(scene: int, rng, model, checker, dt: float, tally: Tally) -> None:
    q_start = np.zeros(model.n_joints)
    markers, via = random_scene(rng, checker, q_start, n_obstacles=int(rng.integers(1, 6)),
                                n_via=int(rng.integers(1, 5)))
    specs, rejected = marker_array_to_specs(markers, topics.BASE_FRAME)
    if rejected:
        tally.violations['scene_rejected'] += 1
        return
    world = CollisionWorld(model, obstacles_from_specs(specs))
    t0 = time.perf_counter()
    try:
        result = plan(world, q_start, via)
    except PlanningError as e:
        tally.refused[e.reason] += 1
        tally.plan_s += time.perf_counter() - t0
        return
    tally.plan_s += time.perf_counter() - t0
    tally.planned += 1
    t1 = time.perf_counter()
    st = result.trajectory.sample(dt)
    msg = arrays_to_joint_trajectory(model.joint_names, st.t, st.q, st.qd, st.qdd, stamp_ns=scene)
    arrays = joint_trajectory_to_arrays(msg, model.joint_names)
    report = checker.check(arrays.times, arrays.positions, solids_from_markers(markers))
    if np.linalg.norm(checker.frame_origins(arrays.positions[-1])[0, -1] - via[-1]) > 1e-6:
        tally.violations['missed_last_via_point'] += 1
    tally.check_s += time.perf_counter() - t1
    tally.samples += report.samples
    tally.pairs += report.pairs_checked
    tally.min_clearance = min(tally.min_clearance, report.min_clearance)
    for v in report.violations:
        tally.violations[v[0]] += 1
    if report.violations and len(tally.worst) < 5:
        tally.worst.append((scene, report.violations[:3]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--scenes', type=int, default=10_000)
    ap.add_argument('--seed', type=int, default=20261212)
    ap.add_argument('--dt', type=float, default=0.01, help='trajectory sample period (s)')
    args = ap.parse_args()
    model = default_model()
    checker = SafetyChecker(model)
    rng = np.random.default_rng(args.seed)
    tally = Tally()
    # SIGINT or SIGTERM stops the run and prints what it found so far (a shell starts a
    # background job with SIGINT ignored, hence both, and the default handler put back)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    t_start = time.perf_counter()
    try:
        for scene in range(args.scenes):
            run_scene(scene, rng, model, checker, args.dt, tally)
            tally.scenes += 1
            if (scene + 1) % 100 == 0:
                print(f'  {scene + 1} scenes, {tally.planned} planned, {sum(tally.violations.values())} violations '
                      f'({time.perf_counter() - t_start:.0f} s)', flush=True)
    except KeyboardInterrupt:
        print(f'  interrupted after {tally.scenes} scenes', flush=True)
    total = time.perf_counter() - t_start
    t = tally
    print(f'\nSafety invariants over {t.scenes} random scenes of {args.scenes} asked (seed {args.seed}, '
          f'samples every {args.dt:g} s)')
    print(f'machine: {describe()}\n')
    rows = [('scenes', t.scenes), ('planned', t.planned),
            ('refused by the planner', f'{sum(t.refused.values())} ' + str(dict(t.refused.most_common()))),
            ('samples checked', t.samples), ('coal pairs computed', t.pairs),
            ('min clearance (mm)', f'{t.min_clearance * 1e3:.3f} (margin {model.clearance_margin * 1e3:g})'),
            ('violations', f'{sum(t.violations.values())} ' + str(dict(t.violations))),
            ('planning time (s, total / mean)', f'{t.plan_s:.1f} / {t.plan_s / max(1, t.scenes) * 1e3:.1f} ms'),
            ('checking time (s, total / per sample)', f'{t.check_s:.1f} / {t.check_s / max(1, t.samples) * 1e6:.1f} us'),
            ('wall time (s)', f'{total:.1f}')]
    print('quantity | value')
    print('--- | ---')
    for k, v in rows:
        print(f'{k} | {v}')
    for scene, v in t.worst:
        print(f'scene {scene}: {v}')


if __name__ == '__main__':
    main()
