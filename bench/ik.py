"""
IK benchmark: ours beside numpy-ours, DLS on pinocchio and ikpy.

IK benchmark: ours (the compiled kernel, single and batch) beside numpy-ours (the same
policy as plain Python / numpy, the reference), a damped-least-squares IK on pinocchio (joint
clamping, step cap) and ikpy (position-only), on the paper circle (n = 100, 10, 20) and on
FK-sampled targets, with the paper's figures as a reference column; the kernels' cold start
(compile into an empty cache) and warm start (load from the cache); then the ik_node over DDS
on localhost at 100 and 1000 requests/s. Prints the tables and rewrites the IK section of
docs/benchmarks.md with them (machine line, load, date); never asserts (benchmarks are not
tests).

    ./snake bench ik [--targets 10000] [--baseline-targets 1000] [--dds-seconds 3] [--no-cold]
                     [--no-docs] [--only-teleop]
"""
from __future__ import annotations

import argparse
import datetime
import os
from pathlib import Path
import re
import subprocess
import sys
import tempfile
import time
import warnings

import numpy as np
import pinocchio as pin
from snake_description import default_model, tip_position
from snake_description.paths import paper_cases, paper_circle
from snake_description.urdf import build_pinocchio_model, generate_urdf, link_name
from snake_kinematics import compiled, IkSolver, policy, UnreachableError
from snake_kinematics.ik_node import deeper
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import OK, status_level, status_values
from snake_msgs_bridge.geometry import array_to_point_stamped
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.testing.isolation import isolate_environment, lease_domain, NodeProcess
from snake_msgs_bridge.testing.machine import describe
from snake_msgs_bridge.testing.probe import Probe

# Section 4, MATLAB, i3 2.4 GHz
PAPER = {'latency': '61 ms (mean)', 'ok1mm': '92 %', 'error': '0.37 ± 0.36 mm'}
MODEL = default_model()
ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / 'docs' / 'benchmarks.md'
BEGIN, END = '<!-- bench ik: begin (written by ./snake bench ik) -->', '<!-- bench ik: end -->'


# ------------------------------------------------------------------ solvers under test

class OursCold:
    """One target, no seed."""

    def __init__(self, solver):
        self.solver = solver

    def __call__(self, p):
        return self.solver.solve(p).q


class OursTracking:
    """Seeded by the previous answer (how teleoperation and the planner call it)."""

    def __init__(self, solver):
        self.solver, self.seed = solver, None

    def __call__(self, p):
        q = self.solver.solve(p, seed=self.seed).q
        self.seed = q
        return q


class PinocchioDLS:
    """
    Damped least squares on pinocchio's frame Jacobian.

    Damped least squares on pinocchio's frame Jacobian: q <- clip(q + J^T (J J^T + l^2 I)^-1 e),
    joints at a limit that the step pushes outwards frozen for that step, step capped at
    0.2 rad (or m), from the zero pose, until |e| < 1e-12 m or 300 iterations.
    """

    def __init__(self, iters=300, damping=1e-4, max_step=0.2, tol=1e-12):
        self.pm = build_pinocchio_model(MODEL)
        self.data = self.pm.createData()
        self.fid = self.pm.getFrameId(link_name(MODEL.n_joints))
        self.bid = self.pm.getFrameId('base_link')
        self.idx = np.array([self.pm.joints[self.pm.getJointId(n)].idx_q
                             for n in MODEL.joint_names])
        self.lo, self.hi = np.asarray(MODEL.lower), np.asarray(MODEL.upper)
        self.iters, self.damping, self.max_step, self.tol = iters, damping, max_step, tol
        pin.framesForwardKinematics(self.pm, self.data, pin.neutral(self.pm))
        self.wMb = self.data.oMf[self.bid].copy()

    def __call__(self, p):
        target = self.wMb.act(np.asarray(p, float))
        q = np.zeros(MODEL.n_joints)
        qp = pin.neutral(self.pm)
        for _ in range(self.iters):
            qp[self.idx] = q
            pin.forwardKinematics(self.pm, self.data, qp)
            pin.updateFramePlacement(self.pm, self.data, self.fid)
            e = target - self.data.oMf[self.fid].translation
            n = np.linalg.norm(e)
            if n < self.tol:
                break
            J = pin.computeFrameJacobian(self.pm, self.data, qp, self.fid,
                                         pin.LOCAL_WORLD_ALIGNED)[:3][:, self.idx]
            lam = self.damping * min(1.0, n / 1e-3)
            free = np.ones(q.size)
            for _ in range(q.size):   # joints at a limit that the step pushes outwards are frozen
                Jf = J * free
                dq = Jf.T @ np.linalg.solve(Jf @ Jf.T + lam * lam * np.eye(3), e)
                out = (((q <= self.lo) & (dq < 0)) | ((q >= self.hi) & (dq > 0))) & (free > 0)
                if not out.any():
                    break
                free[out] = 0.0
            m = np.abs(dq).max()
            if m > self.max_step:
                dq *= self.max_step / m
            q = np.clip(q + dq, self.lo, self.hi)
        return q


class IkpyPositionOnly:
    """ikpy 3 (scipy least squares) on the same URDF, position only, from the zero pose."""

    def __init__(self):
        import ikpy.chain
        path = Path(tempfile.mkdtemp(prefix='snake-ikpy-')) / 'snake.urdf'
        path.write_text(generate_urdf(MODEL))
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            self.chain = ikpy.chain.Chain.from_urdf_file(str(path), base_elements=['base_link'])
        names = [link.name for link in self.chain.links]
        self.active = [names.index(n) for n in MODEL.joint_names]
        self.chain.active_links_mask = np.array([i in self.active for i in range(len(names))])
        self.init = np.zeros(len(names))

    def __call__(self, p):
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            full = self.chain.inverse_kinematics(np.asarray(p, float), initial_position=self.init)
        return np.asarray(full)[self.active]


# ------------------------------------------------------------------ measuring

def run(fn, P):
    """(latencies s, configurations) of fn over the rows of P, one call per target."""
    lat = np.empty(len(P))
    Q = np.full((len(P), MODEL.n_joints), np.nan)
    for i, p in enumerate(P):
        t0 = time.perf_counter_ns()
        try:
            Q[i] = fn(p)
        except UnreachableError:
            pass
        lat[i] = (time.perf_counter_ns() - t0) * 1e-9
    return lat, Q


def quality(P, Q):
    """Errors by the description's FK, limits checked independently of every solver."""
    ok_rows = np.all(np.isfinite(Q), axis=1)
    err = np.full(len(P), np.inf)
    err[ok_rows] = np.linalg.norm(tip_position(MODEL, Q[ok_rows]) - P[ok_rows], axis=1)
    inlim = ok_rows & np.all((Q >= MODEL.lower) & (Q <= MODEL.upper), axis=1)
    err = np.where(inlim, err, np.inf)
    fin = err[np.isfinite(err)]
    return {'exact': float(np.mean(err < 1e-9)), 'mm': float(np.mean(err < 1e-3)),
            'mean': float(fin.mean()) if fin.size else float('nan'),
            'max': float(err.max())}


def fmt_row(name, targets, lat, q):
    med, p99 = np.median(lat) * 1e6, np.percentile(lat, 99) * 1e6
    unit = lambda us: f'{us:.1f} µs' if us < 1000 else f'{us / 1e3:.2f} ms'   # noqa: E731
    return (f'| {name} | {targets} | {unit(med)} | {unit(p99)} | {q["exact"] * 100:.1f} % '
            f'| {q["mm"] * 100:.1f} % '
            f'| {q["mean"]:.2e} m | {q["max"]:.2e} m |')


# ------------------------------------------------------------------ DDS round trip
#
# The requests come from a separate sender process (this file with --send), so pacing the
# requests never competes with receiving the answers. A request's stamp is the sender's
# CLOCK_MONOTONIC (time.perf_counter_ns, the same clock in every process) just before it is
# published, so a status's round trip is its arrival time minus its own stamp. The receiver
# takes the statuses and solutions raw (no deserialisation while measuring; each callback
# drains its subscription's queue) and decodes the statuses afterwards. Every sent stamp is
# accounted for: answered OK, answered ERROR, shed (an explicit 'shed' status) or lost.

_WARM_STAMPS = 10 ** 9   # warm-up requests carry stamps below 1 s; measured ones are monotonic ns


def send_requests(rate: float, n: int) -> int:
    """
    Send the paced requests (the sender process).

    The sender process: once matched, warm-up requests every 20 ms until the parent says
    'go' on stdin, then n requests paced at `rate`; prints the sent stamps as one JSON line.
    """
    import json
    import select
    import sys

    import rclpy
    rclpy.init()
    node = rclpy.create_node('bench_ik_sender')
    pub = node.create_publisher(topics.IK_REQUEST.msg_class, topics.IK_REQUEST.name,
                                deeper(topics.IK_REQUEST.qos, n + 1000))
    circle = paper_circle(100)
    msgs = [array_to_point_stamped(p, 0, 'base_link') for p in circle]
    deadline = time.monotonic() + 30.0
    while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    warm = 0
    while not select.select([sys.stdin], [], [], 0.02)[0]:
        warm += 1
        m = msgs[warm % 100]
        m.header.stamp.sec, m.header.stamp.nanosec = 0, warm
        pub.publish(m)
    sys.stdin.readline()
    stamps = []
    period = 1e9 / rate
    clock = time.perf_counter_ns
    t_start = clock()
    last = 0
    for k in range(n):
        due = t_start + k * period
        while (left := due - clock()) > 0:
            if left > 2e5:
                time.sleep((left - 1e5) * 1e-9)
        stamp = max(clock(), last + 1)
        last = stamp
        m = msgs[k % 100]
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 10 ** 9)
        pub.publish(m)
        stamps.append(stamp)
    print(json.dumps(stamps), flush=True)
    time.sleep(0.5)   # let reliable retransmissions finish before the writer goes away
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def dds_round_trip(rates, seconds: float, log_dir: Path):
    """{rate: (round trips ms, sent, lost, OK, shed, achieved rate)} for the ik_node process."""
    import json
    import subprocess
    import sys

    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    lease = lease_domain()
    isolate_environment(lease.domain_id)
    proc = NodeProcess('snake_kinematics', 'ik_node', log_dir / 'ik_node.log',
                       params={'seed_from_last_solution': True})
    out = {}
    try:
        with Probe('bench_ik_probe') as probe:
            statuses, solutions = [], [0]
            clock = time.perf_counter_ns

            def drained(store):
                def on_message(data):
                    store(clock(), data)
                    sub = subs[id(store)]
                    with sub.handle:
                        while (taken := sub.handle.take_message(sub.msg_type, True)) is not None:
                            store(clock(), taken[0])
                return on_message

            def keep_status(t, data):
                statuses.append((t, data))

            def count_solution(t, data):
                solutions[0] += 1

            subs = {}
            for topic, store in ((topics.IK_STATUS, keep_status),
                                 (topics.IK_SOLUTION, count_solution)):
                subs[id(store)] = probe.node.create_subscription(
                    topic.msg_class, topic.name, drained(store), deeper(topic.qos, 20000),
                    raw=True)
            if not probe.wait_for_subscribers(topics.IK_REQUEST, timeout=30.0):
                raise RuntimeError(f'ik_node did not come up:\n{proc.output()}')
            for rate in rates:
                n = int(rate * seconds)
                statuses.clear()
                solutions[0] = 0
                sender = subprocess.Popen([sys.executable, str(Path(__file__).resolve()),
                                           '--send', str(rate), str(n)],
                                          stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
                # warm-up: until an answer to one of this sender's requests arrived (matched
                # both ways)
                if not probe.spin_until(lambda: statuses, 30.0):
                    sender.kill()
                    raise RuntimeError(f'no answer to the warm-up requests:\n{proc.output()}')
                sender.stdin.write('go\n')
                sender.stdin.flush()
                while sender.poll() is None:
                    probe.executor.spin_once(timeout_sec=0.05)
                sent = json.loads(sender.stdout.read())
                wanted = set(sent)
                t_wait = time.monotonic()

                def measured():
                    return sum(1 for _, d in statuses if _stamp_of(d) in wanted)

                while measured() < n and time.monotonic() - t_wait < 10.0:
                    probe.spin_until(lambda: False, 0.2)
                rtt, ok, shed, seen = [], 0, 0, set()
                for t, data in statuses:
                    msg = deserialize_message(data, DiagnosticArray)
                    stamp = time_to_ns(msg.header.stamp)
                    if stamp not in wanted or stamp in seen:
                        continue
                    seen.add(stamp)
                    if status_values(msg).get('reason') == 'shed':
                        shed += 1
                        continue
                    rtt.append((t - stamp) * 1e-6)
                    ok += status_level(msg) == OK
                achieved = (n - 1) / ((sent[-1] - sent[0]) * 1e-9) if n > 1 else rate
                out[rate] = (np.array(rtt), n, n - len(seen), ok, shed, achieved)
    finally:
        proc.stop()
        lease.release()
    return out


def _stamp_of(data: bytes) -> int:
    """
    Return the header stamp (ns) of a serialised DiagnosticArray.

    The header stamp (ns) of a serialised DiagnosticArray (little-endian CDR: 4 bytes of
    encapsulation, then int32 sec and uint32 nanosec).
    """
    sec = int.from_bytes(data[4:8], 'little', signed=True)
    return sec * 10 ** 9 + int.from_bytes(data[8:12], 'little')


# ------------------------------------------------------------------ main

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument('--targets', type=int, default=10_000,
                    help='FK-sampled targets (default 10000)')
    ap.add_argument('--baseline-targets', type=int, default=1000,
                    help='how many of those the slow baselines run (default 1000; ikpy takes ms '
                         'each)')
    ap.add_argument('--dds-seconds', type=float, default=3.0,
                    help='seconds of requests per DDS rate')
    ap.add_argument('--no-dds', action='store_true', help='skip the DDS round trip')
    ap.add_argument('--only-dds', action='store_true', help='only the DDS round trip')
    ap.add_argument('--no-cold', action='store_true',
                    help='skip the kernel cold/warm start measurement')
    ap.add_argument('--no-docs', action='store_true', help='do not rewrite docs/benchmarks.md')
    ap.add_argument('--only-teleop', action='store_true',
                    help='only the teleop control cycle (replaces that table of the IK section)')
    # the sender process
    ap.add_argument('--send', nargs=2, metavar=('RATE', 'N'), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.send:
        return send_requests(float(args.send[0]), int(args.send[1]))

    import numba
    versions = (f'numpy {np.__version__}', f'numba {numba.__version__}',
                f'pinocchio {pin.__version__}')
    now = datetime.datetime.now(datetime.timezone.utc)
    given = argv if argv is not None else sys.argv[1:]
    lines = [f'machine: {describe(*versions)}',
             f'load average at start: {load()}; run {now:%Y-%m-%d %H:%M} UTC',
             f'command: ./snake bench ik {" ".join(given)}'.rstrip()]
    print('\n'.join(lines))

    def out(text=''):
        print(text)
        lines.append(text)

    if args.only_teleop:
        teleop_cycle(out)
        out(f'load average at end: {load()}')
        if not args.no_docs:
            write_teleop_doc(lines)
        return 0

    if not args.only_dds:
        if not args.no_cold:
            cold_start(out)
        single_and_batch(args, out)
        where_the_time_goes(out)
        teleop_cycle(out)
    if not args.no_dds:
        out()
        out('| ik_node over DDS (localhost, Fast DDS) | requests | achieved rate '
            '| round trip median | p99 '
            '| max | lost | shed | OK |')
        out('|---|---|---|---|---|---|---|---|---|')
        log_dir = Path(tempfile.mkdtemp(prefix='snake-bench-ik-'))
        runs = dds_round_trip((100, 1000), args.dds_seconds, log_dir)
        for rate, (rtt, n, lost, ok, shed, achieved) in runs.items():
            if rtt.size == 0:
                out(f'| {rate} req/s | {n} | {achieved:.0f}/s | - | - | - | {lost} | {shed} '
                    f'| {ok} |')
                continue
            out(f'| {rate} req/s | {n} | {achieved:.0f}/s | {np.median(rtt):.2f} ms '
                f'| {np.percentile(rtt, 99):.2f} ms '
                f'| {rtt.max():.2f} ms | {lost} | {shed} | {ok} |')
    out()
    out(f'load average at end: {load()}')
    if not args.no_docs:
        write_doc(lines)
    return 0


def load() -> str:
    """Return the 1, 5 and 15 minute load averages (the machine is shared; 2 cores)."""
    return ' / '.join(f'{v:.1f}' for v in os.getloadavg())


def write_doc(lines) -> None:
    """Rewrite the IK section of docs/benchmarks.md (between its markers) with this run."""
    body = [ln if ln.startswith('|') or not ln else f'{ln}  ' for ln in lines]
    block = '\n'.join([BEGIN, '', *body, '', END])
    text = DOC.read_text(encoding='utf-8') if DOC.is_file() else '# Benchmarks\n'
    if BEGIN in text and END in text:
        text = re.sub(re.escape(BEGIN) + '.*?' + re.escape(END), lambda _: block, text, flags=re.S)
    else:
        text = text.rstrip() + '\n\n## IK\n\n' + block + '\n'
    DOC.parent.mkdir(parents=True, exist_ok=True)
    DOC.write_text(text, encoding='utf-8')
    print(f'wrote the IK section of {DOC.relative_to(ROOT)}')


def write_teleop_doc(lines) -> None:
    """
    Replace the teleop control cycle table of the IK section of docs/benchmarks.md.

    The table and this run's machine, load and command lines (--only-teleop) go where the
    table was; the rest of the section (its own run's lines) stays.
    """
    start = next(i for i, ln in enumerate(lines) if ln.startswith('| teleop control cycle'))
    note = [f'{ln}  ' for ln in lines[:3]]
    block = '\n'.join(['teleop control cycle, its own run:  ', *note, '',
                       *lines[start:-1], '', f'{lines[-1]}  '])
    text = DOC.read_text(encoding='utf-8')
    section = re.search(re.escape(BEGIN) + '.*?' + re.escape(END), text, flags=re.S)
    if section is None:
        raise SystemExit('docs/benchmarks.md has no IK section: run ./snake bench ik first')
    body = section.group(0)
    old = re.search(r'(teleop control cycle, its own run:.*?\n\n)?\| teleop control cycle.*?'
                    r'(\n\n(load average at end: [^\n]*\n\n?)?|\n(?=<!--))', body, flags=re.S)
    if old is None:
        raise SystemExit('the IK section of docs/benchmarks.md has no teleop table')
    body = body[:old.start()] + block + '\n\n' + body[old.end():]
    DOC.write_text(text[:section.start()] + body + text[section.end():], encoding='utf-8')
    print(f'wrote the teleop table of the IK section of {DOC.relative_to(ROOT)}')


def cold_start(out) -> None:
    """
    Measure the kernels' compile and load times, each in a fresh process.

    The kernels' compile time into an empty cache, and their load time from it, each in a
    fresh process (import of numba and the package not included).
    """
    code = ('from snake_kinematics import compiled as c; from snake_planner import compiled as p; '
            'from snake_planner import teleop_kernels as k; '
            'import time; t = time.perf_counter(); c.warm_up(); t1 = time.perf_counter(); '
            'p.warm_up(); t2 = time.perf_counter(); k.warm_up(); '
            'print(t1 - t, t2 - t1, time.perf_counter() - t2)')
    with tempfile.TemporaryDirectory(prefix='snake-numba-') as d:
        env = {**os.environ, 'SNAKE_NUMBA_CACHE_DIR': d}
        cold = [float(v) for v in subprocess.run(
            [sys.executable, '-c', code], env=env, check=True, capture_output=True,
            text=True).stdout.split()[-3:]]
        warm = [float(v) for v in subprocess.run(
            [sys.executable, '-c', code], env=env, check=True, capture_output=True,
            text=True).stdout.split()[-3:]]
    out()
    out('| kernel start (numba, fresh process) | IK kernels | planner kernels (clearance, '
        'edge costs) | teleop kernels (checks, projection, tip FK) |')
    out('|---|---|---|---|')
    out(f'| cold: compile into an empty cache (what ./snake setup does once) | {cold[0]:.1f} s '
        f'| {cold[1]:.1f} s | {cold[2]:.1f} s |')
    out(f'| warm: load from the cache (every node start) | {warm[0]:.2f} s | {warm[1]:.2f} s '
        f'| {warm[2]:.2f} s |')


def single_and_batch(args, out) -> None:
    rng = np.random.default_rng(2020)
    Q = rng.uniform(MODEL.lower, MODEL.upper, size=(args.targets, MODEL.n_joints))
    P_fk = tip_position(MODEL, Q)
    P_circle = np.vstack([paper_circle(n) for n in paper_cases()])
    nb = min(args.baseline_targets, args.targets)
    ours, ref = IkSolver(MODEL), IkSolver(MODEL, compiled=False)   # kernels ready (not timed)

    header = ('| solver | targets | median | p99 | success < 1e-9 m | success < 1 mm '
              '| mean error | max error |\n'
              '|---|---|---|---|---|---|---|---|')
    rows = []
    dls, ikpy_ = PinocchioDLS(), IkpyPositionOnly()
    for label, P in ((f'paper circle (n = {"+".join(map(str, paper_cases()))})', P_circle),
                     (f'FK-sampled ({len(P_fk)})', P_fk)):
        rows.append(f'| **{label}** | | | | | | | |')
        seeds = np.clip(Q + rng.normal(0, 0.05, Q.shape) * [0, 1, 1, 1, 1, 1], MODEL.lower,
                        MODEL.upper)
        for name, solver in (('ours', ours), ('numpy-ours', ref)):
            lat, Qs = run(OursCold(solver), P)
            rows.append(fmt_row(f'{name}, single (no seed)', len(P), lat, quality(P, Qs)))
            if P is P_circle:
                lat, Qs = [], []
                for n in paper_cases():   # each circle tracked from its first point
                    l_, q_ = run(OursTracking(solver), paper_circle(n))
                    lat.append(l_)
                    Qs.append(q_)
                lat, Qs = np.concatenate(lat), np.vstack(Qs)
                rows.append(fmt_row(f'{name}, single (seeded by previous point)', len(P), lat,
                                    quality(P, Qs)))
                if name == 'ours':   # the same, 50 times over: a p99 of 6 500 calls, not 130
                    lat, Qs = [], []
                    for _ in range(50):
                        for n in paper_cases():
                            l_, q_ = run(OursTracking(solver), paper_circle(n))
                            lat.append(l_)
                            Qs.append(q_)
                    lat, Qs = np.concatenate(lat), np.vstack(Qs)
                    rows.append(fmt_row(f'{name}, single (seeded by previous point), 50 rounds',
                                        len(lat), lat, quality(np.vstack([P] * 50), Qs)))
            else:
                lat = np.empty(len(P))
                Qs = np.empty_like(Q)
                for i in range(len(P)):
                    t0 = time.perf_counter_ns()
                    Qs[i] = solver.solve(P[i], seed=seeds[i]).q
                    lat[i] = (time.perf_counter_ns() - t0) * 1e-9
                rows.append(fmt_row(f'{name}, single (seed 0.05 rad from the answer)', len(P),
                                    lat, quality(P, Qs)))
        Pb = P if len(P) <= nb else P[:nb]
        lat, Qs = run(dls, Pb)
        rows.append(fmt_row('DLS on pinocchio (clamped, step cap)', len(Pb), lat, quality(Pb, Qs)))
        lat, Qs = run(ikpy_, Pb)
        rows.append(fmt_row(f'ikpy {__import__("ikpy").__version__} position-only', len(Pb), lat,
                            quality(Pb, Qs)))
        rows.append(f'| paper (MATLAB, i3 2.4 GHz) | 130 | {PAPER["latency"]} | | '
                    f'| {PAPER["ok1mm"]} '
                    f'| {PAPER["error"]} | |')
    out()
    out(header)
    out('\n'.join(rows))

    # batch
    out()
    out(f'| batch (solve_batch) | targets | ours ({ours.threads} threads) | ours targets/s '
        '| ours, 1 thread | ours, single calls (solve per row) '
        '| numpy-ours | numpy-ours targets/s | solved | max error |')
    out('|---|---|---|---|---|---|---|---|---|---|')
    one = IkSolver(MODEL, threads=1)
    P_big = np.vstack([P_fk] * max(1, 100_000 // len(P_fk)))
    Q_big = np.vstack([Q] * max(1, 100_000 // len(P_fk)))
    for label, P, seeds in (('FK-sampled, no seed', P_big, None),
                            ('FK-sampled, seed 0.05 rad from the answer',
                             P_big, np.clip(Q_big + rng.normal(0, 0.05, Q_big.shape)
                                            * [0, 1, 1, 1, 1, 1],
                                            MODEL.lower, MODEL.upper)),
                            ('paper circle x 100, no seed', np.vstack([P_circle] * 100), None)):
        times = {'ours': (np.inf, None), 'one': (np.inf, None), 'ref': (np.inf, None)}
        # ours on 2 threads and on 1 alternate (the best of 3 each), so both see the same load
        for name, solver in [('ours', ours), ('one', one)] * 3 + [('ref', ref)]:
            t0 = time.perf_counter()
            res = solver.solve_batch(P, seeds=seeds)
            times[name] = (min(times[name][0], time.perf_counter() - t0), res)
        t, res = times['ours']
        one_s, ref_s = times['one'][0], times['ref'][0]
        m = min(len(P), 20_000)            # single calls over the first rows, same seeds
        t0 = time.perf_counter()
        for i in range(m):
            ours.solve(P[i], seed=None if seeds is None else seeds[i])
        single = m / (time.perf_counter() - t0)
        out(f'| {label} | {len(P)} | {t * 1e3:.1f} ms | {len(P) / t:,.0f} '
            f'| {len(P) / one_s:,.0f}/s | {single:,.0f}/s '
            f'| {ref_s * 1e3:.0f} ms | {len(P) / ref_s:,.0f} | {int(res.ok.sum())} '
            f'| {np.nanmax(res.error_m):.1e} m |')


def where_the_time_goes(out, n=5000) -> None:
    """
    Split a single seeded call into the kernel, numba's dispatch and the Python wrapper.

    kernel: the compiled policy per target inside one solve_rows call (1 thread, no
    dispatch); one compiled call: compiled.solve_fast from Python (dispatch, argument
    unboxing, result boxing included); solve: IkSolver.solve (argument routing and the
    IkSolution). Newton runs per target are counted on the plain-Python reference.
    """
    rng = np.random.default_rng(7)
    Q = rng.uniform(MODEL.lower, MODEL.upper, size=(n, MODEL.n_joints))
    P = np.ascontiguousarray(tip_position(MODEL, Q))
    S = np.clip(Q + rng.normal(0, 0.05, Q.shape) * [0, 1, 1, 1, 1, 1], MODEL.lower, MODEL.upper)
    ik = IkSolver(MODEL, threads=1)
    ref = IkSolver(MODEL, compiled=False)
    cv, w, grid = (np.array(v) for v in (ik.chain.vector, ik.default_weights, ik.grid))
    out()
    out('| where a single call goes (median per target) | seeded (0.05 rad) | no seed |')
    out('|---|---|---|')
    cols = {}
    for label, seeds in (('seeded', S), ('home', np.ascontiguousarray(
            np.broadcast_to(np.asarray(ik.chain.home), S.shape)))):
        res = np.empty((n, compiled.ROW))
        kernel = 0.0   # per chunk of 250 rows the least of 5 runs (a shared machine preempts)
        for a in range(0, n, 250):
            Pa, Sa, ra = P[a:a + 250], seeds[a:a + 250], res[a:a + 250]
            kernel += min(_timed(lambda: compiled.solve_rows(cv, Pa, Sa, w, False, 0.0, grid,
                                                             ra)) for _ in range(5))
        kernel /= n
        q = np.empty(6)
        fast = _median_call(lambda i: compiled.solve_fast(cv, grid, w, P[i], seeds[i], np.nan,
                                                          q), n)
        whole = _median_call(lambda i: ik.solve(P[i], seed=seeds[i]), n)
        calls = []
        orig = policy.newton
        policy.newton = lambda *a: (calls.append(1), orig(*a))[1]
        try:
            for i in range(1000):
                ref.solve(P[i], seed=seeds[i])
        finally:
            policy.newton = orig
        cols[label] = (kernel, fast, whole, len(calls) / 1000)
    us = '{:.2f} µs'.format
    for name, k in (('kernel (compiled policy, in a batch loop)', 0),
                    ('one compiled call from Python (solve_fast)', 1),
                    ('IkSolver.solve (the whole call)', 2)):
        out(f'| {name} | {us(cols["seeded"][k] * 1e6)} | {us(cols["home"][k] * 1e6)} |')
    seeded, home = cols['seeded'], cols['home']
    out(f'| dispatch and boxing (call - kernel) | {us((seeded[1] - seeded[0]) * 1e6)} '
        f'| {us((home[1] - home[0]) * 1e6)} |')
    out(f'| Newton runs per target | {cols["seeded"][3]:.2f} | {cols["home"][3]:.2f} |')


def teleop_cycle(out, cycles=600) -> None:
    """
    Time teleop's control cycle (TeleopCore.step, in process) and split it by callee.

    Velocity mode in the default scene from a bent pose, the direction turning every 50
    cycles (0.01 m/s along +x, +y, -z, -x), one step per 10 ms grid cycle, the first 50
    cycles not counted; ours (TeleopCore(compiled=True): the speed search of a line cycle in
    one numba call where it can be (teleop_kernels.search_line: the local projection, the
    family IK, the candidate checks, the refinement), else one call per tried speed, the tip
    FK and the setpoint's clearance compiled too) beside numpy-ours (TeleopCore(compiled=False):
    the numpy checks, CollisionWorld(compiled=False), the plain-Python IK). Wall time
    (perf_counter) and the thread's CPU time (thread_time: the machine is shared, so a cycle
    preempted by another process shows in the wall time only; its clock costs about a
    microsecond per reading here). The split times, per cycle, the IK solves called from
    Python (the family member outside search_line, the goal check), the speed search and
    candidate checks (Checker.search_line / try_point / verify: projection, family IK inside
    search_line, limits, braking sequence, its FK, tip steps, line, clearance), the tip FK
    (Checker.tip / tips) and the setpoint's clearance (Checker.clearance); the rest is the
    cycle's own Python and numpy.
    """
    from snake_planner import teleop, teleop_motions
    from snake_planner.obstacles import load_scene, scene_path

    obstacles = load_scene(scene_path('default'))
    ref = IkSolver(MODEL, compiled=False)
    q_start = np.array([0.0, 0.2, 0.4, 0.3, 0.2, 0.1])
    for solver in (teleop.solve, lambda model, p, **kw: ref.solve(p, **kw)):
        solver(MODEL, tip_position(MODEL, q_start), seed=q_start)   # the solvers made first
    results = {}
    for name in ('ours', 'numpy-ours'):
        spent = {'IK solve (Python calls)': 0.0, 'speed search and checks': 0.0, 'tip FK': 0.0,
                 'setpoint clearance': 0.0}
        saved = {(mod, 'solve'): getattr(mod, 'solve') for mod in (teleop, teleop_motions)}

        def timed(key, fn):
            def wrapper(*a, **kw):
                t0 = time.perf_counter_ns()
                try:
                    return fn(*a, **kw)
                finally:
                    spent[key] += time.perf_counter_ns() - t0
            return wrapper

        for mod in (teleop, teleop_motions):
            fn = mod.solve if name == 'ours' else (lambda model, p, **kw: ref.solve(p, **kw))
            mod.solve = timed('IK solve (Python calls)', fn)
        try:
            core = teleop.TeleopCore(MODEL, teleop.TeleopConfig.for_model(MODEL),
                                     compiled=name == 'ours')
            core.set_obstacles(obstacles)
            ch = core.checker
            ch.search_line = timed('speed search and checks', ch.search_line)
            ch.try_point = timed('speed search and checks', ch.try_point)
            ch.verify = timed('speed search and checks', ch.verify)
            ch.tip = timed('tip FK', ch.tip)
            ch.tips = timed('tip FK', ch.tips)
            ch.clearance = timed('setpoint clearance', ch.clearance)
            core.set_joint_state(q_start)
            t = 10 ** 9
            lat, cpu = [], []
            for k in range(cycles):
                if k % 50 == 0:
                    v = np.array([[0.01, 0, 0], [0, 0.01, 0], [0, 0, -0.01], [-0.01, 0, 0]][
                        (k // 50) % 4])
                if k == 50:                 # the first 50 cycles warm up
                    spent.update(dict.fromkeys(spent, 0.0))
                core.command_velocity(v, t)
                t += core.period_ns
                c0 = time.thread_time_ns()
                t0 = time.perf_counter_ns()
                core.step(t)
                t1 = time.perf_counter_ns()
                cpu.append(time.thread_time_ns() - c0)
                lat.append(t1 - t0)
        finally:
            for (mod, key), fn in saved.items():
                setattr(mod, key, fn)
        lat, cpu = np.array(lat[50:]) * 1e-3, np.array(cpu[50:]) * 1e-3
        results[name] = (lat, cpu, {k: v * 1e-3 / len(lat) for k, v in spent.items()})
    out()
    out('| teleop control cycle (TeleopCore.step, default scene, velocity mode) | ours '
        '| numpy-ours |')
    out('|---|---|---|')
    a, b = results['ours'], results['numpy-ours']
    out(f'| median per cycle (wall) | {np.median(a[0]):.1f} µs | {np.median(b[0]):.1f} µs |')
    out(f'| median per cycle (CPU of the thread) | {np.median(a[1]):.1f} µs '
        f'| {np.median(b[1]):.1f} µs |')
    out(f'| p99 (wall) | {np.percentile(a[0], 99):.1f} µs | {np.percentile(b[0], 99):.1f} µs |')
    out(f'| mean per cycle (wall) | {a[0].mean():.1f} µs | {b[0].mean():.1f} µs |')
    out(f'| mean per cycle (CPU of the thread) | {a[1].mean():.1f} µs | {b[1].mean():.1f} µs |')
    for key in a[2]:
        out(f'| of the wall mean: {key} | {a[2][key]:.1f} µs | {b[2][key]:.1f} µs |')
    out("| of the wall mean: the cycle's own Python and numpy | "
        f'{a[0].mean() - sum(a[2].values()):.1f} µs '
        f'| {b[0].mean() - sum(b[2].values()):.1f} µs |')
    out('| target | ≤ 30 µs | |')


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _median_call(fn, n) -> float:
    lat = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        fn(i)
        lat[i] = time.perf_counter_ns() - t0
    return float(np.median(lat)) * 1e-9


if __name__ == '__main__':
    raise SystemExit(main())
