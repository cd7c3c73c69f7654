"""
./snake demo — the paper's study (Section 4) on real nodes, recorded, with a report.

Every node runs as its own installed executable on a private ROS domain with
localhost-only discovery: recorder, description_node, robot_node, ik_node, torque_node,
obstacle_node, planner_node. The demo talks to them only over their topics: IK queries on
the paper circle, plan requests the planner streams to the simulated robot, torque queries
along the planned trajectories. The report is then computed from the MCAP recording.
--profile sets planner_node's time law (smooth by default); the report gives the other
profile's durations for the same requests, computed in process by the planner core.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
from pathlib import Path
import signal
import sys
import tempfile
import time

import numpy as np
from snake_description import default_model
from snake_description.paths import paper_cases, paper_circle
from snake_msgs_bridge.joint_state import joint_state_to_arrays
from snake_msgs_bridge.netns import HostNetwork, NetnsError
from snake_msgs_bridge.testing.isolation import isolate_environment, lease_domain
from snake_msgs_bridge.testing.probe import Probe
from snake_msgs_bridge.trajectory import joint_trajectory_to_arrays
from snake_planner.collision import CollisionWorld
from snake_planner.obstacles import load_scene, scene_path
from snake_planner.planning import plan, PlannerOptions
from snake_planner.smooth import PROFILES, timed_plan

from . import analysis, plots
from .drive import CASE_STAMP, Driver, StudyError, wait_for_recorder
from .hosts import round_trip_note, round_trips, wrappers
from .progress import Phase
from .report import write_report
from .results import headline, profiles, streamed_profile
from .stack import NodeSpec, Stack

# bag folder inside the run folder: recording/recording_0.mcap + metadata.yaml
RECORDING = 'recording'


def parse_args(argv):
    p = argparse.ArgumentParser(prog='./snake demo', description=__doc__.strip().splitlines()[0])
    p.add_argument('--scene', default='default',
                   help='obstacle scene: a name shipped with snake_planner (default, empty, '
                        'cluttered, impossible) or a YAML file')
    p.add_argument('--points', type=int, nargs='+', default=None,
                   help="via-point counts of the circle cases (default: the paper's 100 10 20)")
    p.add_argument('--out', type=Path, default=None,
                   help='run folder (default: a new one under runs/)')
    p.add_argument('--no-plots', action='store_true', help='skip the PNG figures')
    p.add_argument('--mode', choices=('kinematic', 'dynamic'), default='kinematic',
                   help='robot_node simulation mode')
    p.add_argument('--profile', choices=PROFILES, default='smooth',
                   help="planner_node's time law: smooth (one spline through the planned "
                        'waypoints, at rest only at its ends; default) or stop_at_via_points '
                        "(the paper's: at rest at every via-point)")
    p.add_argument('--view', action='store_true',
                   help='also start the viewer node: the study live in the browser (URL '
                        'printed); a screenshot (headless chromium, if installed) goes into the '
                        'report')
    p.add_argument('--view-port', type=int, default=8080, help='TCP port of the page with --view')
    p.add_argument('--hosts', type=int, choices=(1, 3), default=1,
                   help='3: robot, compute and operator hosts (network namespaces, root; '
                        'docs/multi_host.md)')
    p.add_argument('--static-peers', action='store_true',
                   help='with --hosts 3: discovery through ROS_STATIC_PEERS as well as multicast')
    p.add_argument('--report-only', action='store_true',
                   help='do not run: rebuild the report of the run folder given with --out from '
                        'its recording')
    args = p.parse_args(argv)
    if args.points and min(args.points) < 1:
        p.error('--points must be positive')
    if Path(args.scene).suffix in ('.yaml', '.yml'):
        args.scene = str(Path(args.scene).resolve())
        if not Path(args.scene).is_file():
            p.error(f'no scene file {args.scene}')
    return args


def run_folder(out: Path | None) -> Path:
    if out is None:
        Path('runs').mkdir(exist_ok=True)
        return Path(tempfile.mkdtemp(prefix=time.strftime('%Y%m%d-%H%M%S-'), dir='runs')).resolve()
    out = out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    return out


def node_specs(out: Path, args) -> list[NodeSpec]:
    return [
        NodeSpec('snake_msgs_bridge', 'recorder', 'recorder', {'output': str(out / RECORDING)}),
        NodeSpec('snake_description', 'description_node', 'description_node'),
        NodeSpec('snake_dynamics', 'robot_node', 'robot_node', {'mode': args.mode}),
        NodeSpec('snake_kinematics', 'ik_node', 'ik_node'),
        NodeSpec('snake_dynamics', 'torque_node', 'torque_node'),
        NodeSpec('snake_planner', 'obstacle_node', 'obstacle_node', {'scene': args.scene}),
        NodeSpec('snake_planner', 'planner_node', 'planner_node', {'profile': args.profile}),
    ] + ([NodeSpec('snake_viewer', 'viewer', 'viewer', {'port': args.view_port})] if args.view
         else [])


def view_url(args) -> str:
    return f'http://127.0.0.1:{args.view_port}/'


def take_view_screenshot(out: Path, url: str, name: str) -> Path | None:
    """Return a screenshot of the live page into the run folder (None without chromium)."""
    from snake_viewer import browser
    if browser.chromium() is None:
        print('[demo] no chromium: no screenshot of the page (./snake setup installs it)',
              file=sys.stderr)
        return None
    try:
        return browser.screenshot(url, out / name)
    except Exception as e:  # noqa: BLE001 - the study's result does not depend on the picture
        print(f'[demo] screenshot of {url} failed: {e}', file=sys.stderr)
        return None


def other_profile(world: CollisionWorld, points: np.ndarray, traj, ran: str) -> dict:
    """
    Return the same request timed by the profile that did not run.

    Return the same request timed by the profile that did not run, by the planner core in process
    from the streamed trajectory's first setpoint (planner_node's start): study.json fields
    other_profile, other_circle_duration_s (first to last via-point), other_duration_s (whole
    motion) and other_refused (smooth's refusal reason, '' if none; durations nan).
    """
    other = next(p for p in PROFILES if p != ran)
    start = joint_trajectory_to_arrays(traj, world.model.joint_names).positions[0]
    timed = timed_plan(world, plan(world, start, points, PlannerOptions()), other)
    if timed.refused is not None:
        return {'other_profile': other, 'other_circle_duration_s': float('nan'),
                'other_duration_s': float('nan'), 'other_refused': timed.refused.reason}
    return {'other_profile': other,
            'other_circle_duration_s': float(timed.via_times[-1] - timed.via_times[0]),
            'other_duration_s': float(timed.trajectory.duration), 'other_refused': ''}


def drive(probe: Probe, model, cases: list[int], scene: str, started: set) -> list[dict]:
    """Run the study over topics with the `started` nodes; return study.json's case entries."""
    driver = Driver(probe, model.joint_names, subscribers=2)   # the server and the recorder
    wait_for_recorder(probe, started)
    if not probe.spin_until(lambda: driver.joint_states, timeout=20.0):
        raise StudyError('no /joint_states from robot_node')
    free_world = CollisionWorld(model, ())
    scene_world = CollisionWorld(model, load_scene(scene_path(scene)))
    entries = []
    for c, n in enumerate(cases):
        base = CASE_STAMP * (c + 1)
        points = paper_circle(n)
        with Phase(f'case n = {n}: IK of {n} circle points over /snake/ik', total=n) as ph:
            ik_stamps = driver.ik(points, base, progress=ph)
        with Phase(f'case n = {n}: plan through {n} via-points on the scene, '
                   'stream to the robot') as ph:
            q_start = joint_state_to_arrays(driver.joint_states[-1], model.joint_names).position
            plan_stamp, values, traj = driver.plan_and_execute(points, base + 500_000)
            ph.note(f"planned in {float(values['planning_time_s']) * 1e3:.1f} ms, "
                    f"{float(values['duration_s']):.3f} s of motion, "
                    f"min clearance {float(values['min_clearance_m']) * 1e3:.2f} mm; executed to "
                    'rest')
            free = plan(free_world, q_start, points, PlannerOptions())
            ph.note(f'same request without obstacles (planner core in process): '
                    f'{free.report.planning_time_s * 1e3:.1f} ms')
            other = other_profile(scene_world, points, traj, streamed_profile(values))
            ph.note(f"profile {streamed_profile(values)} streamed; {other['other_profile']} "
                    f"(planner core in process): {other['other_duration_s']:.3f} s of motion"
                    + (f" (refused: {other['other_refused']})" if other['other_refused'] else ''))
        with Phase(f'case n = {n}: torques along the {len(traj.points)}-point trajectory over '
                   '/snake/dynamics') as ph:
            tvals = driver.torques_for(traj, base + 600_000)
            ph.note(f"computed in {float(tvals['compute_time_us']) / 1e3:.2f} ms")
        entries.append({'n': n, 'ik_stamps': ik_stamps, 'plan_stamp': plan_stamp,
                        'torque_stamp': base + 600_000,
                        'plan_time_free_s': free.report.planning_time_s, **other})
    return entries


def report(out: Path, model, margin: float, no_plots: bool) -> Path:
    rec = analysis.Recording(out / RECORDING)
    study = analysis.load_study(out)
    ik = analysis.ik_cases(rec, model, study)
    obstacles = analysis.scene_obstacles(rec)
    motion = analysis.motion_cases(rec, model, study, obstacles)
    sections = []
    if not no_plots:
        pngs = []
        for m in motion:
            png = out / f'poses_n{m.n}.png'
            ik_case = next(c for c in ik if c.n == m.n)
            plots.poses_3d(png, f'n = {m.n}: planned poses at the via-points, obstacles, desired '
                                'vs reached',
                           analysis.poses_at_via_points(
                               model, m), ik_case.targets, ik_case.reached, obstacles)
            pngs.append(png)
        sections.append(('Poses along the circle (Figs. 7 and 10)',
                         'Planned poses at each via-point (colour: order), the obstacles of the '
                         "scene, the desired via-points and the tips reached by the IK node's "
                         'solutions (FK).', pngs))
        plots.motion_profiles(out / 'motion_profiles.png', motion)
        kind = ('one cycloid-timed spline, at rest only at its ends'
                if all(m.profile == 'smooth' for m in motion) else 'cycloidal segments')
        sections.append(('Motion profiles (Fig. 9)', 'Planned joint positions, velocities and '
                         f'accelerations (profile {profiles(motion)}: ' + kind +
                         ', at the shortest limit-respecting durations).',
                         [out / 'motion_profiles.png']))
        torque_pngs = []
        for m in motion:
            plots.torques(out / f'torques_n{m.n}.png', m)
            torque_pngs.append(out / f'torques_n{m.n}.png')
        sections.append(('Joint torques (Fig. 8)', 'Efforts returned by torque_node along each '
                         'planned trajectory (pinocchio RNEA with rotor inertia, gravity of the '
                         'horizontal mount).',
                         torque_pngs))
        if (out / 'viewer.png').is_file():
            sections.append(('Live view (./snake demo --view)', "The viewer node's page at the "
                             'end of the study, as headless Chromium renders it: the robot posed '
                             'by /joint_states, the obstacles with their clearance shells, the '
                             'planned tip path and the executed trace, IK targets and the status '
                             'panel.', [out / 'viewer.png']))
        plots.clearance(out / 'clearance.png', motion, margin)
        sections.append(('Clearance of the executed motion', 'Nearest link-obstacle distance '
                         '(FCL/coal) of every recorded /joint_states sample, against the '
                         'clearance margin.', [out / 'clearance.png']))
    table_case = min(motion, key=lambda m: abs(m.n - 20))
    notes = [f'IK cases n = {", ".join(str(c.n) for c in ik)}: '
             f'{sum(int(np.isfinite(c.error_m).sum()) for c in ik)} of {sum(c.n for c in ik)} '
             'points answered; errors are FK of the recorded solutions.',
             'Dynamics time: torque_node compute time per trajectory divided by its points.',
             'Planning without obstacles: the planner core in process on the same requests.',
             f'Motion profile streamed by planner_node: {profiles(motion)} (its status values); '
             "the other profile's durations: the planner core in process on the same requests "
             "from the same start, on the scene's obstacles.",
             f'Recording: {RECORDING}/ (rosbag2 bag folder with MCAP; `ros2 bag info '
             f'{RECORDING}`).']
    if 'round_trips' in study:
        notes.append(round_trip_note(study['round_trips'], study.get('hosts', 1)))
    md, _ = write_report(out, headline(ik, motion, model.velocity_limit), sections,
                         analysis.table2_rows(model, table_case), notes)
    return md


def _terminate(signum, frame):
    raise KeyboardInterrupt  # SIGTERM shuts the stack down like Ctrl-C


def main(argv=None) -> int:
    signal.signal(signal.SIGTERM, _terminate)
    args = parse_args(argv)
    t_start = time.monotonic()
    model = default_model()
    if args.report_only:
        if args.out is None or not (args.out / 'study.json').is_file():
            print('[demo] --report-only needs --out RUN_FOLDER of a finished run', file=sys.stderr)
            return 2
        print('[demo] report: '
              f'{report(args.out.resolve(), model, model.clearance_margin, args.no_plots)}')
        return 0
    out = run_folder(args.out)
    lease = lease_domain()
    isolate_environment(lease.domain_id)
    cases = args.points or list(paper_cases())
    try:
        net = HostNetwork().up() if args.hosts > 1 else None
    except NetnsError as e:
        lease.release()
        print(f'[demo] --hosts {args.hosts}: {e}', file=sys.stderr)
        return 2
    if net is not None:
        os.environ.update(net.ros_env(static_peers=args.static_peers))
        where = 'hosts ' + ', '.join(f'{h.role} {h.address}' for h in net.hosts.values())
        discovery = 'SUBNET discovery' + (', static peers' if args.static_peers else '')
    else:
        where, discovery = 'one host', 'localhost-only discovery'
    print(f'[demo] run folder {out}; ROS_DOMAIN_ID={lease.domain_id}, {where} ({discovery})')
    stack = Stack(node_specs(out, args), out, wrappers(net))
    codes: dict[str, int] = {}
    failed = None
    try:
        client_host = net.inside('operator') if net else contextlib.nullcontext()
        with client_host, Probe('snake_demo') as probe:
            with Phase(f'starting {len(stack.specs)} nodes', total=len(stack.specs)) as ph:
                stack.start(probe, on_ready=lambda name: ph.step())
            if args.view:
                print(f'[demo] live view: {view_url(args)}')
            entries = drive(probe, model, cases, args.scene,
                            {spec.node_name for spec in stack.specs})
            if args.view:
                with Phase('screenshot of the live view (headless chromium)'):
                    take_view_screenshot(out, view_url(args), 'viewer.png')
            study = {'cases': entries, 'scene': args.scene, 'mode': args.mode,
                     'profile': args.profile}
            if net is not None:   # after the study: the recording holds these requests too
                with Phase('cross-host IK round trips, one request at a time'):
                    study.update(hosts=args.hosts, round_trips=round_trips(probe))
            (out / 'study.json').write_text(json.dumps(study, indent=1))
    except (StudyError, RuntimeError) as e:
        failed = str(e)
    except KeyboardInterrupt:
        failed = 'interrupted'
    finally:
        with Phase('stopping the nodes'):
            codes = stack.stop()
        if net is not None:
            net.down()
        lease.release()
    bad = {k: v for k, v in codes.items() if v != 0}
    if failed == 'interrupted':
        print(
            f'[demo] interrupted; every node stopped, the recording is closed: {out / RECORDING}',
            file=sys.stderr)
        return 130
    if failed or bad:
        print(f'[demo] FAILED: {failed or ""} {"exit codes " + str(bad) if bad else ""}; logs in '
              f'{out}',
              file=sys.stderr)
        return 1
    with Phase('report from the recording'):
        md = report(out, model, model.clearance_margin, args.no_plots)
    print(md.read_text().split('\n\n- ')[0].split('\n', 2)[2])
    print(f'[demo] done in {time.monotonic() - t_start:.1f} s. Run folder: {out}')
    print(f'[demo] report: {md} and {out / "report.html"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
