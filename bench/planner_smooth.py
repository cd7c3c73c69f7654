"""
Smooth-motion benchmark.

On the paper circle (n = 10, 20, 100, start q = 0) the planner's per-segment motion (rest at every
via-point) against one smooth motion through the same configurations
(snake_planner.smooth.smooth_plan) and the full-speed lower bound (every joint covering each |dq_j|
at its velocity limit), with the time to build and verify the smooth motion, the clearance it
keeps, and the streaming calls planner_node would make (stop_at at 41 instants, rest_is_clear from
the start). Prints two tables; never asserts.

    ./snake bench planner_smooth [--repeats 3] [--scenes default cluttered]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from snake_description import default_model
from snake_description.paths import paper_cases, paper_circle
from snake_msgs_bridge.testing.machine import describe
from snake_planner.collision import CollisionWorld
from snake_planner.obstacles import load_scene, scene_path
from snake_planner.planning import plan
from snake_planner.smooth import rest_is_clear, smooth_plan, SmoothError


def full_speed_bound(model, W: np.ndarray) -> float:
    """Lower bound (s) on any motion through the configurations W (m, n) in order."""
    if len(W) < 2:
        return 0.0
    return float(np.sum(np.max(np.abs(np.diff(W, axis=0)) / model.velocity_limit, axis=1)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--repeats', type=int, default=3,
                        help='smooth_plan runs per case (after one warm-up)')
    parser.add_argument('--scenes', nargs='+', default=['default', 'cluttered'])
    args = parser.parse_args()
    model = default_model()
    print(f'machine: {describe()}\n')
    streaming = []
    head = (f'| {"scene":9} | {"n":>3} | {"first->last via: per-seg / smooth / bound s":>44} | '
            f'{"from q=0: per-seg / smooth / bound s":>37} | {"build ms":>13} | '
            f'{"min clear. mm":>13} | {"chords":>6} | {"inserted":>8} |')
    print(head)
    print('|' + '|'.join('-' * (len(c)) for c in head.split('|')[1:-1]) + '|')
    for scene in args.scenes:
        world = CollisionWorld(model, load_scene(scene_path(scene)))
        for n in sorted(paper_cases()):
            result = plan(world, np.zeros(model.n_joints), paper_circle(n))
            vias = result.waypoints[result.via_index]
            seg = result.via_times[-1] - result.via_times[0]
            bound_via = full_speed_bound(model, vias)
            bound_all = full_speed_bound(model, result.waypoints)
            try:
                smooth_plan(world, result)
                times = []
                for _ in range(args.repeats):
                    t0 = time.perf_counter()
                    traj, via_times, report = smooth_plan(world, result)
                    times.append(time.perf_counter() - t0)
            except SmoothError as e:
                print(f'| {scene:9} | {n:3d} | {seg:14.3f} / refused ({e.reason}): {e}')
                continue
            smooth = via_times[-1] - via_times[0]
            ms = 1e3 * np.array(times)
            print(f'| {scene:9} | {n:3d} | {seg:14.3f} / {smooth:12.3f} / {bound_via:12.3f} | '
                  f'{result.trajectory.duration:11.3f} / {traj.duration:9.3f} / {bound_all:9.3f} '
                  f'| {ms.mean():6.0f} ± {ms.std():4.0f} | {report.min_clearance_m * 1e3:13.2f} | '
                  f'{report.chords:6d} | {report.inserted:8d} |')
            stops, lengths = [], []
            for t in np.linspace(0.0, traj.duration, 41):
                t0 = time.perf_counter()
                lengths.append(traj.stop_at(t, model).duration)
                stops.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            clear = rest_is_clear(world, traj, 0.0)
            streaming.append((scene, n, 1e3 * np.mean(stops), 1e3 * np.max(stops),
                              np.mean(lengths[1:-1]),
                              np.max(lengths), 1e3 * (time.perf_counter() - t0), clear))
    print(f'\n| {"scene":9} | {"n":>3} | {"stop_at ms mean / max":>21} | '
          f'{"stop s mean / max":>17} | {"rest_is_clear ms":>16} | {"clear":>5} |')
    print(f'|{"-" * 11}|{"-" * 5}|{"-" * 23}|{"-" * 19}|{"-" * 18}|{"-" * 7}|')
    for scene, n, mean, worst, stop_mean, stop_max, ms, clear in streaming:
        print(f'| {scene:9} | {n:3d} | {mean:9.1f} / {worst:9.1f} | {stop_mean:7.3f} / '
              f'{stop_max:7.3f} | {ms:16.0f} | {str(clear):>5} |')
    print("\nper-seg: the planner's rest-to-rest cycloids; smooth: one cycloid over one C2 "
          'spline through the same configurations, rest only at the ends; bound: sum over '
          f'segments of max_j |dq_j| / v_max_j (v_max = {model.velocity_limit.tolist()}, a_max = '
          f'{model.acceleration_limit.tolist()}).\n'
          'build: smooth_plan (fit, knot-spacing search, proven timing, proven swept clearance) '
          'on this machine.')


if __name__ == '__main__':
    main()
