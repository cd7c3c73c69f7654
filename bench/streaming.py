"""Streaming benchmark: planner_node's /snake/joint_command stream, today's (the main
branch's installed nodes, started from its checkout) beside ours (this checkout), in one
run, interleaved. Prints; never asserts.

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

    ./snake bench streaming [--rates 100 500 1000] [--requests 200] [--interval 0.05]
                            [--main /work/main] [--skip-cpu]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
from geometry_msgs.msg import Point, Pose, PoseArray
from rclpy.qos import QoSProfile
from snake_description import default_model
from snake_description.paths import paper_circle
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import OK, status_level, status_values
from snake_msgs_bridge.isolation import isolate_environment, lease_domain, ros_args
from snake_msgs_bridge.joint_state import joint_state_to_arrays
from snake_msgs_bridge.machine import describe
from snake_msgs_bridge.probe import Probe
from snake_msgs_bridge.stamps import ns_to_time, time_to_ns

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
        """utime + stime (clock ticks) of the node and its child processes (the planning child)."""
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
        self.commands, self.states, self.statuses = [], [], []
        self.probe.node.create_subscription(
            topics.JOINT_COMMAND.msg_class, topics.JOINT_COMMAND.name, self.commands.append, deep
        )
        self.probe.node.create_subscription(
            topics.JOINT_STATES.msg_class, topics.JOINT_STATES.name, self.states.append, deep
        )
        self.probe.node.create_subscription(
            topics.PLAN_STATUS.msg_class,
            topics.PLAN_STATUS.name,
            self.statuses.append,
            topics.PLAN_STATUS.qos,
        )
        self.stamp = 1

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
            (d.max(), np.percentile(d, 99), len(d), time.monotonic() - t_req) if len(d) else None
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
    """Idle and streaming CPU per node; the variants' windows interleaved."""
    sessions = {name: Session(root, 100.0, logdir) for name, root in roots.items()}
    result = {name: {} for name in roots}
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
    finally:
        for s in sessions.values():
            s.close()
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--rates', nargs='*', type=float, default=[100.0, 500.0, 1000.0])
    parser.add_argument('--requests', type=int, default=200)
    parser.add_argument('--interval', type=float, default=0.05)
    parser.add_argument('--main', default='/work/main')
    parser.add_argument('--window', type=float, default=10.0)
    parser.add_argument('--skip-cpu', action='store_true')
    args = parser.parse_args()
    lease = lease_domain()
    isolate_environment(lease.domain_id)
    roots = {'today': Path(args.main), 'ours': ROOT}
    logdir = Path(os.environ.get('TMPDIR', '/tmp')) / f'streaming-bench-{os.getpid()}'
    logdir.mkdir(parents=True, exist_ok=True)
    print(
        f'machine: {describe()}; load average {os.getloadavg()[0]:.1f} at start '
        '(shared machine: both '
        f'variants measured in this run, interleaved)\n'
    )
    print(
        '| rate Hz | variant | period p50 / p99 / max ms | largest gap ms '
        f'({args.requests} pre-empting '
        'requests, 20 via-points, smooth) | p99 gap ms | stop after /joint_states stop: '
        'stop sent, '
        'stop time s, travel, bound time s, bound travel, last setpoint at rest, '
        'last setpoint after the last '
        f'state s |'
    )
    print('|---|---|---|---|---|---|')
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
            stop = (
                f'{st[0]}, {st[1]:.3f}, {st[2]:.4f}, {st[3]:.3f}, {st[4]:.4f}, {st[5]}, '
                f'{st[6]:.3f}'
                if st
                else '-'
            )
            print(f'| {rate:g} | {name} | {jit} | {pre} | {p99} | {stop} |', flush=True)
    if not args.skip_cpu:
        cpu = cpu_windows(roots, args.window, logdir)
        names = [exe for _, exe, _ in STACK]
        print(
            f'\nCPU, % of one core over {args.window:g} s windows '
            '(/proc utime+stime, the planning child '
            'included), /joint_states at 100 Hz; streaming: a 100-via-point plan at 100 Hz'
        )
        print('| phase | variant | ' + ' | '.join(names) + ' | total |')
        print('|---|---|' + '---|' * (len(names) + 1))
        for phase in ('idle', 'streaming'):
            for name in roots:
                row = cpu[name].get(phase, {})
                print(
                    f'| {phase} | {name} | '
                    + ' | '.join(f'{row.get(n, float("nan")):.1f}' for n in names)
                    + f' | {sum(row.values()):.1f} |'
                )
    lease.release()


if __name__ == '__main__':
    main()
