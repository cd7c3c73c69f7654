"""
Streaming benchmark.

Planner_node's /snake/joint_command stream, today's beside ours, in one run, interleaved.

Today's: the nodes as they were before the streaming work (commit BASELINE_REV, planning in
the request callback), exported once into build/bench-baseline-<rev>/ and set up there with
its own `./snake setup`; or any built checkout given with --main. Ours: this checkout.
Prints; never asserts.

Per variant and streaming rate (planner_node rate_hz):
- jitter: setpoint period p50 / p99 / max during one long smooth motion (no requests);
- pre-emption: the largest gap between consecutive setpoints while `--requests` plan
  requests (profile smooth, 20 via-points each, every `--interval` s) arrive mid-motion;
- stop: robot_node killed mid-motion (its /joint_states stop): when the last setpoint
  went out, how far the commands moved after the stop began, and the limit-bound minimum
  (every joint braking at its acceleration limit from the velocity it had: time
  max_j |v_j| / a_j, distance max_j v_j^2 / (2 a_j)); today's planner streams no stop
  (travel shown: robot_node coasting velocity_timeout = 0.1 s at the last velocity);
- CPU (% of one core, /proc utime + stime of each node and its children, 10 s windows) of
  the seven nodes idle, and of robot_node + planner_node while streaming at 100 Hz.

- torque query round trip (100 points, one at a time) and ik_node at 1000 requests/s.

    ./snake bench streaming [--rates 100 500 1000] [--requests 200] [--interval 0.05]
                            [--main CHECKOUT] [--skip-cpu] [--queries 200] [--ik-seconds 3]
                            [--only cpu]   (the CPU windows alone, a minute or two)
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import signal
import subprocess
import time

from geometry_msgs.msg import Point, Pose, PoseArray
import numpy as np
from rclpy.qos import QoSProfile
from snake_description import default_model
from snake_description.paths import paper_circle
from snake_msgs_bridge import topics
from snake_msgs_bridge.cdr_joint_state import decode_joint_state
from snake_msgs_bridge.diagnostics import OK, status_level, status_values
from snake_msgs_bridge.joint_state import joint_state_to_arrays
from snake_msgs_bridge.stamps import ns_to_time, time_to_ns
from snake_msgs_bridge.testing.isolation import isolate_environment, lease_domain, ros_args
from snake_msgs_bridge.testing.machine import describe
from snake_msgs_bridge.testing.probe import Probe

ROOT = Path(__file__).resolve().parents[1]
MODEL = default_model()
TICK = os.sysconf('SC_CLK_TCK')
STACK = [
    ('snake_description', 'description_node', {}),
    ('snake_planner', 'obstacle_node', {'scene': 'default'}),
    ('snake_dynamics', 'robot_node', {}),
    ('snake_dynamics', 'torque_node', {}),
    ('snake_kinematics', 'ik_node', {}),
    ('snake_planner', 'teleop_node', {}),
    ('snake_planner', 'planner_node', {'profile': 'smooth'}),
]


class Started:
    """A node started from a checkout with its `./snake run` (its own venv and overlay)."""

    def __init__(self, root: Path, pkg: str, exe: str, params: dict, log: Path):
        self.name = exe
        self._log = open(log, 'wb')
        self.proc = subprocess.Popen(
            [str(root / 'snake'), 'run', pkg, exe, *ros_args(params)],
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )

    def cpu_ticks(self) -> int:
        """Return utime + stime (clock ticks) of the node and its children (the planning child)."""
        total = 0
        pids = [self.proc.pid] + children(self.proc.pid)
        for pid in pids:
            try:
                fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
                total += int(fields[11]) + int(fields[12])
            except (OSError, IndexError):
                pass
        return total

    def kill(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.kill()
        self._log.close()


def children(pid: int) -> list[int]:
    out = []
    for d in Path('/proc').iterdir():
        if d.name.isdigit():
            try:
                if int(d.joinpath('stat').read_text().rsplit(')', 1)[1].split()[1]) == pid:
                    out.append(int(d.name))
            except (OSError, IndexError, ValueError):
                pass
    return out


def request(points, stamp_ns):
    msg = PoseArray()
    msg.header.frame_id = topics.BASE_FRAME
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.poses = [Pose(position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))) for p in points]
    return msg


class Session:
    """One variant's stack and a probe that records every command, state and status."""

    def __init__(self, root: Path, rate_hz: float, logdir: Path, names=None):
        self.nodes = {}
        for pkg, exe, params in STACK:
            if names is None or exe in names:
                extra = {'rate_hz': rate_hz} if exe == 'planner_node' else {}
                self.nodes[exe] = Started(
                    root, pkg, exe, {**params, **extra}, logdir / f'{root.name}-{exe}.log'
                )
        self.probe = Probe('streaming_bench')
        deep = QoSProfile(depth=1000000, reliability=topics.JOINT_COMMAND.qos.reliability)
        # commands and states are kept as the bytes DDS delivered and decoded when read
        # (cdr_joint_state): a probe building 1000 Python messages a second took a large share
        # of the 2 cores the measured planner runs on, and fell seconds behind its stream
        self._raw = {'commands': [], 'states': []}
        self._decoded = {'commands': [], 'states': []}
        self.statuses = []
        self.probe.node.create_subscription(
            topics.JOINT_COMMAND.msg_class, topics.JOINT_COMMAND.name,
            self._raw['commands'].append, deep, raw=True
        )
        self.probe.node.create_subscription(
            topics.JOINT_STATES.msg_class, topics.JOINT_STATES.name,
            self._raw['states'].append, deep, raw=True
        )
        self.probe.node.create_subscription(
            topics.PLAN_STATUS.msg_class,
            topics.PLAN_STATUS.name,
            self.statuses.append,
            topics.PLAN_STATUS.qos,
        )
        self.stamp = 1

    def _messages(self, kind: str) -> list:
        raw, done = self._raw[kind], self._decoded[kind]
        done.extend(decode_joint_state(b) for b in raw[len(done):len(raw)])
        return done

    @property
    def commands(self) -> list:
        """Every /snake/joint_command received so far (decoded views, in arrival order)."""
        return self._messages('commands')

    @property
    def states(self) -> list:
        """Every /joint_states received so far (decoded views, in arrival order)."""
        return self._messages('states')

    def plan(self, points, timeout=120.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.stamp += 1
            n = len(self.statuses)
            self.probe.publish(topics.PLAN_REQUEST, request(points, self.stamp))
            if self.probe.spin_until(lambda: len(self.statuses) > n, 60.0):
                s = self.statuses[-1]
                if status_level(s) == OK:
                    return True
                if status_values(s)['reason'] not in (
                    'no_obstacles',
                    'no_joint_state',
                    'superseded',
                ):
                    return False
            self.probe.spin_for(0.2)
        return False

    def close(self) -> None:
        self.probe.close()
        for n in self.nodes.values():
            n.stop()


def stamps(cmds) -> np.ndarray:
    return np.array([time_to_ns(c.header.stamp) for c in cmds], dtype=np.int64)


def streaming_run(root: Path, rate: float, args, logdir: Path) -> dict:
    s = Session(root, rate, logdir, names={'obstacle_node', 'robot_node', 'planner_node'})
    out = {}
    try:
        assert s.probe.wait_for_subscribers(topics.PLAN_REQUEST, timeout=60.0)
        circle = paper_circle(20)
        if not s.plan(circle):
            return {'error': 'no plan'}
        # jitter: a quiet stretch of the long motion
        s.probe.spin_for(0.3)
        a = len(s.commands)
        s.probe.spin_for(2.0)
        d = np.diff(stamps(s.commands[a:])) * 1e-9
        out['jitter'] = (np.percentile(d, 50), np.percentile(d, 99), d.max()) if len(d) else None
        # pre-emption
        a = len(s.commands)
        t_req = time.monotonic()
        for k in range(args.requests):
            s.stamp += 1
            pts = circle if k % 2 else circle[::-1]
            s.probe.publish(topics.PLAN_REQUEST, request(pts, s.stamp))
            s.probe.spin_for(args.interval)
        b = len(s.commands)
        d = np.diff(stamps(s.commands[a:b])) * 1e-9
        out['preempt'] = (
            (d.max(), np.percentile(d, 99), len(d), time.monotonic() - t_req,
             int(np.sum(d > 1.5 / rate))) if len(d) else None
        )
        # stop after /joint_states stop: plan the circle, kill the robot mid-motion
        s.probe.spin_for(1.0)
        if s.plan(circle[::-1]):
            s.probe.spin_for(1.0)
            a, n_status = len(s.commands), len(s.statuses)
            killed = time.time_ns()
            s.nodes['robot_node'].kill()
            s.probe.spin_for(3.0)
            last_state = max(
                time_to_ns(m.header.stamp)
                for m in s.states
                if time_to_ns(m.header.stamp) <= killed
            )
            cmds = s.commands[a:]
            ns = stamps(cmds)
            arr = [
                joint_state_to_arrays(c, MODEL.joint_names, require=('position', 'velocity'))
                for c in cmds
            ]
            q = np.array([x.position for x in arr])
            v = np.array([x.velocity for x in arr])
            stops = [st for st in s.statuses[n_status:] if 'stop_duration_s' in status_values(st)]
            if stops:
                began = ns[-1] - int(float(status_values(stops[0])['stop_duration_s']) * 1e9)
                i = max(int(np.searchsorted(ns, began)), 1)
                v0 = v[i - 1]
                out['stop'] = (
                    'streamed',
                    (ns[-1] - ns[i - 1]) * 1e-9,
                    float(np.max(np.abs(q[-1] - q[i - 1]))),
                    float(np.max(np.abs(v0) / MODEL.acceleration_limit)),
                    float(np.max(v0**2 / (2 * MODEL.acceleration_limit))),
                    bool(np.all(v[-1] == 0)),
                    (ns[-1] - last_state) * 1e-9,
                )
            else:
                v0 = v[-1]
                # robot_node's velocity_timeout: it coasts at the last velocity, then holds
                coast = 0.1
                out['stop'] = (
                    'none',
                    0.0,
                    float(np.max(np.abs(v0)) * coast),
                    float(np.max(np.abs(v0) / MODEL.acceleration_limit)),
                    float(np.max(v0**2 / (2 * MODEL.acceleration_limit))),
                    bool(np.all(v[-1] == 0)),
                    (ns[-1] - last_state) * 1e-9,
                )
    finally:
        s.close()
    return out


def cpu_windows(roots: dict, window: float, logdir: Path) -> dict:
    """
    Idle and streaming CPU per node; the variants' windows interleaved.

    Each variant's stack runs in a ROS domain of its own: in one domain each node would take
    both robots' /joint_states (200 Hz) and both planners would command both robots.
    Returns {variant: {phase: {node: % of one core}}}, and 'load' {phase: 1-min load
    average at the end of the phase's windows}.
    """
    leases, own = {name: lease_domain() for name in roots}, os.environ.get('ROS_DOMAIN_ID')
    sessions = {}
    try:
        for name, root in roots.items():
            os.environ['ROS_DOMAIN_ID'] = str(leases[name].domain_id)
            sessions[name] = Session(root, 100.0, logdir)
    finally:
        os.environ.pop('ROS_DOMAIN_ID', None)
        if own is not None:
            os.environ['ROS_DOMAIN_ID'] = own
    result = {name: {} for name in roots}
    result['load'] = {}
    try:
        for s in sessions.values():
            s.probe.wait_for_subscribers(topics.PLAN_REQUEST, timeout=60.0)
        time.sleep(5.0)  # start-up done (the planning child imported, first states flowing)
        for phase in ('idle', 'streaming'):
            for name, s in sessions.items():
                if phase == 'streaming':
                    s.plan(paper_circle(100))
                before = {n: p.cpu_ticks() for n, p in s.nodes.items()}
                t0 = time.monotonic()
                if phase == 'streaming':
                    s.probe.spin_for(window)
                else:
                    time.sleep(window)
                dt = time.monotonic() - t0
                result[name][phase] = {
                    n: 100.0 * (p.cpu_ticks() - before[n]) / TICK / dt for n, p in s.nodes.items()
                }
                if phase == 'streaming':
                    s.probe.publish(topics.PLAN_REQUEST, request([], 999_999))  # ours: cancel
            result['load'][phase] = os.getloadavg()[0]
    finally:
        for s in sessions.values():
            s.close()
        for lease in leases.values():
            lease.release()
    return result


def torque_round_trips(root: Path, queries: int, logdir: Path) -> dict:
    """
    Measure a 100-point torque query's round trip against the torque_node of `root`.

    Round trip: ms from the request published to answer and status both received; also the
    node's own compute_time_us. The client is the same for both variants and does no
    conversion while it measures: the request is serialized once (its stamp patched per
    query), answer and status are taken raw; the last answer is decoded afterwards and
    checked to hold 100 efforts.
    """
    from builtin_interfaces.msg import Duration
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message, serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    rng = np.random.default_rng(2)
    q = rng.uniform(MODEL.lower, MODEL.upper, size=(100, MODEL.n_joints))
    msg = JointTrajectory(joint_names=list(MODEL.joint_names))
    for i in range(100):
        msg.points.append(JointTrajectoryPoint(
            positions=q[i].tolist(), velocities=rng.uniform(-0.5, 0.5, 6).tolist(),
            accelerations=rng.uniform(-1.0, 1.0, 6).tolist(),
            time_from_start=Duration(sec=0, nanosec=10_000_000 * (i + 1))))
    raw = bytearray(serialize_message(msg))
    node = Started(root, 'snake_dynamics', 'torque_node', {},
                   logdir / f'{root.name}-torque_node.log')
    probe = Probe('streaming_bench_torque')
    try:
        answers, statuses = [], []
        for topic, box in ((topics.DYNAMICS_TORQUES, answers), (topics.DYNAMICS_STATUS, statuses)):
            probe.node.create_subscription(
                topic.msg_class, topic.name, box.append, topic.qos, raw=True)
        pub = probe.publisher(topics.DYNAMICS_REQUEST)
        if not probe.wait_for_subscribers(topics.DYNAMICS_REQUEST, timeout=60.0):
            return {'error': 'torque_node did not come up'}
        probe.spin_for(1.0)
        rtt = []
        for k in range(queries + 10):
            raw[4:8] = (k + 1).to_bytes(4, 'little')   # header.stamp.sec
            start = time.perf_counter()
            pub.publish(bytes(raw))
            if not probe.spin_until(lambda: len(answers) > k and len(statuses) > k, 10.0):
                return {'error': f'query {k} timed out'}
            if k >= 10:   # warm-up
                rtt.append((time.perf_counter() - start) * 1e3)
        last = deserialize_message(answers[-1], JointTrajectory)
        assert len(last.points) == 100 and len(last.points[-1].effort) == MODEL.n_joints
        compute = []
        for d in statuses[10:]:
            values = status_values(deserialize_message(d, DiagnosticArray))
            compute.append(float(values['compute_time_us']) * 1e-3)
        return {'rtt': np.array(rtt), 'compute': np.array(compute)}
    finally:
        probe.close()
        node.stop()


def ik_round_trips(root: Path, seconds: float, logdir: Path) -> dict:
    """
    Measure ik_node at 1000 requests/s from `root`'s checkout.

    By that checkout's own bench/ik.py dds_round_trip (a paced sender process, a raw
    receiver); returns its figures.
    """
    code = ('import json, pathlib, sys; sys.path.insert(0, "."); from bench.ik import '
            'dds_round_trip; '
            f'r = dds_round_trip([1000.0], {seconds}, pathlib.Path({str(logdir)!r}))[1000.0]; '
            'print(json.dumps([r[0].tolist(), r[1], r[2], r[3], r[4], r[5]]))')
    out = subprocess.run([str(root / 'snake'), 'exec', 'python', '-c', code], cwd=root,
                         capture_output=True, text=True, timeout=600)
    try:
        rtt, sent, lost, ok, shed, achieved = __import__(
            'json').loads(out.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        return {'error': (out.stderr or out.stdout)[-300:]}
    return {'rtt': np.array(rtt), 'sent': sent, 'lost': lost,
            'ok': ok, 'shed': shed, 'rate': achieved}


#: The last commit before planner_node streamed from its own thread (planning in the request
#: callback, no controlled stops, every node taking /joint_states in its executor).
BASELINE_REV = '597619d'


def baseline_checkout(rev: str) -> Path:
    """
    Return a built checkout of commit rev under build/ (made on first use).

    `git archive` exports the commit (no worktree metadata in .git), then its own
    `./snake setup` builds its .venv and colcon overlay there (a few minutes the first time).
    """
    path = ROOT / 'build' / f'bench-baseline-{rev}'
    if not (path / 'install').is_dir():
        path.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(['git', '-C', str(ROOT), 'archive', rev], check=True,
                                 stdout=subprocess.PIPE).stdout
        subprocess.run(['tar', '-x', '-C', str(path)], input=archive, check=True)
        print(f'baseline {rev}: setting up {path} (first use)', flush=True)
        subprocess.run([str(path / 'snake'), 'setup'], check=True)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--rates', nargs='*', type=float, default=[100.0, 500.0, 1000.0])
    parser.add_argument('--requests', type=int, default=200)
    parser.add_argument('--interval', type=float, default=0.05)
    parser.add_argument('--main', default=None,
                        help='a built checkout to compare with (default: the baseline commit)')
    parser.add_argument('--window', type=float, default=10.0)
    parser.add_argument('--skip-cpu', action='store_true')
    parser.add_argument('--only', choices=['cpu'], default=None,
                        help='run only this section (cpu: the idle and streaming CPU windows)')
    parser.add_argument('--queries', type=int, default=200,
                        help='torque queries per variant (0: none)')
    parser.add_argument(
        '--ik-seconds',
        type=float,
        default=3.0,
        help='ik_node at 1000/s (0: none)')
    args = parser.parse_args()
    if args.only == 'cpu':
        args.rates, args.queries, args.ik_seconds, args.skip_cpu = [], 0, 0.0, False
    lease = lease_domain()
    isolate_environment(lease.domain_id)
    today = Path(args.main) if args.main else baseline_checkout(BASELINE_REV)
    if today.resolve() == ROOT.resolve():
        raise SystemExit('--main is this checkout: nothing to compare with')
    roots = {'today': today, 'ours': ROOT}
    logdir = Path(os.environ.get('TMPDIR', '/tmp')) / f'streaming-bench-{os.getpid()}'
    logdir.mkdir(parents=True, exist_ok=True)
    print(
        f'machine: {describe()}; load average {os.getloadavg()[0]:.1f} at start '
        '(shared machine: both '
        f'variants measured in this run, interleaved)\n'
    )
    if args.rates:
        print(
            '| rate Hz | variant | period p50 / p99 / max ms | largest gap ms '
            f'({args.requests} pre-empting '
            'requests, 20 via-points, smooth) | p99 gap ms | gaps > 1.5 periods / gaps | '
            'stop after /joint_states stop: '
            'stop sent, '
            'stop time s, travel, bound time s, bound travel, last setpoint at rest, '
            'last setpoint after the last '
            f'state s |'
        )
        print('|---|---|---|---|---|---|---|')
    for rate in args.rates:
        for name, root in roots.items():
            r = streaming_run(root, rate, args, logdir)
            if 'error' in r:
                print(f'| {rate:g} | {name} | {r["error"]} |')
                continue
            j = r.get('jitter')
            p = r.get('preempt')
            st = r.get('stop')
            jit = f'{j[0] * 1e3:.2f} / {j[1] * 1e3:.2f} / {j[2] * 1e3:.1f}' if j else '-'
            pre = f'{p[0] * 1e3:.1f}' if p else '-'
            p99 = f'{p[1] * 1e3:.1f}' if p else '-'
            late = f'{p[4]} / {p[2]}' if p else '-'
            stop = (
                f'{st[0]}, {st[1]:.3f}, {st[2]:.4f}, {st[3]:.3f}, {st[4]:.4f}, {st[5]}, '
                f'{st[6]:.3f}'
                if st
                else '-'
            )
            print(f'| {rate:g} | {name} | {jit} | {pre} | {p99} | {late} | {stop} |', flush=True)
    if args.queries:
        print(f'\nTorque query round trip, 100 points, {args.queries} queries one at a time '
              '(publish -> answer and status received; raw client)')
        print('| variant | p50 ms | p99 ms | max ms | node compute_time p50 / p99 ms |')
        print('|---|---|---|---|---|')
        for name, root in roots.items():
            r = torque_round_trips(root, args.queries, logdir)
            if 'error' in r:
                print(f'| {name} | {r["error"]} |')
                continue
            t, c = r['rtt'], r['compute']
            print(f'| {name} | {np.percentile(t, 50):.2f} | {np.percentile(t, 99):.2f} | '
                  f'{t.max():.2f} | '
                  f'{np.percentile(c, 50):.2f} / {np.percentile(c, 99):.2f} |', flush=True)
    if args.ik_seconds:
        print(f'\nik_node at 1000 requests/s for {args.ik_seconds:g} s (bench/ik.py '
              'dds_round_trip of each '
              'checkout)')
        print('| variant | achieved req/s | p50 ms | p99 ms | max ms | sent | lost | shed | OK |')
        print('|---|---|---|---|---|---|---|---|---|')
        for name, root in roots.items():
            r = ik_round_trips(root, args.ik_seconds, logdir)
            if 'error' in r:
                print(f'| {name} | {r["error"]!r} |')
                continue
            t = r['rtt']
            print(f'| {name} | {r["rate"]:.0f} | {np.percentile(t, 50):.2f} | '
                  f'{np.percentile(t, 99):.2f} | '
                  f'{t.max():.2f} | {r["sent"]} | {r["lost"]} | {r["shed"]} | {r["ok"]} |',
                  flush=True)
    if not args.skip_cpu:
        cpu = cpu_windows(roots, args.window, logdir)
        names = [exe for _, exe, _ in STACK]
        print(
            f'\nCPU, % of one core over {args.window:g} s windows '
            '(/proc utime+stime, the planning child '
            'included), /joint_states at 100 Hz; streaming: a 100-via-point plan at 100 Hz'
        )
        print('(each variant in a ROS domain of its own; load: the 1-min load average at the '
              'end of the phase)')
        print('| phase | variant | ' + ' | '.join(names) + ' | total | load |')
        print('|---|---|' + '---|' * (len(names) + 2))
        for phase in ('idle', 'streaming'):
            for name in roots:
                row = cpu[name].get(phase, {})
                print(
                    f'| {phase} | {name} | '
                    + ' | '.join(f'{row.get(n, float("nan")):.1f}' for n in names)
                    + f' | {sum(row.values()):.1f} | {cpu["load"].get(phase, float("nan")):.1f} |'
                )
    lease.release()


if __name__ == '__main__':
    main()
