"""
Random teleoperation scenarios for the property test and bench/teleop.py.

Random teleoperation scenarios for the property test and bench/teleop.py: start poses the core did
not choose (q = 0 exactly, near-stretched, next to joint limits, next to obstacles, anywhere),
random command sequences (Twist, absolute targets, master + clutch), run in process on the core's
100 Hz grid, and every setpoint checked by the independent oracle of safety_oracle.py (pinocchio
FK, coal distances, finite differences).

A scenario's line check: during a Twist segment every setpoint's tip (pinocchio FK) lies
within LINE_TOL of the line through the tip at the moment the command was given, along the
commanded direction; during a target segment, of the line from that tip to the goal
(cycles the core itself reports as `joint_space` excepted: there the straight line was
blocked, and they are counted).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from snake_msgs_bridge import topics
from snake_msgs_bridge.markers import marker_array_to_specs
from snake_planner.obstacle_markers import obstacles_from_specs
from snake_planner.teleop import JOINT_SPACE, TeleopConfig, TeleopCore, UNREACHABLE
from testkit.safety_oracle import SafetyChecker, solids_from_markers
from visualization_msgs.msg import Marker, MarkerArray

LINE_TOL = 5e-4          # m
CAP_TOL = 1.01           # worst tip speed / cap allowed
PERIOD_NS = 10_000_000   # the core's 100 Hz grid


@dataclass
class Outcome:
    """What one scenario produced and what the oracle found."""

    kind: str
    worst_speed_ratio: float = 0.0
    worst_line_dev: float = 0.0
    setpoints: int = 0
    exempt: int = 0
    violations: list = field(default_factory=list)
    targets: int = 0
    reached: int = 0
    at_rest: bool = True


def _unit(v):
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else v


def _on_line(out: Outcome, steps, tips, first: int, last: int, anchor, u, goal=None) -> bool:
    """
    Check setpoints first..last-1 against the line.

    Every setpoint first..last-1 within LINE_TOL of the line; joint_space setpoints are counted
    apart, and after them (targets) the line runs anew from where that motion ended to the goal
    (Twist: along the same direction). Records the first violation.
    """
    for k in range(first, last):
        if steps[k].reason == JOINT_SPACE:
            out.exempt += 1
            anchor = tips[k]
            if goal is not None:
                u = _unit(goal - tips[k])
            continue
        d = tips[k] - anchor
        dev = float(np.linalg.norm(d - (d @ u) * u))
        out.worst_line_dev = max(out.worst_line_dev, dev)
        if dev > LINE_TOL:
            out.violations.append(('line', k, steps[k].reason, dev, LINE_TOL))
            return False
    return True


def sphere_marker(center, radius, oid):
    m = Marker(type=Marker.SPHERE, action=Marker.ADD, ns='prop', id=oid)
    m.header.frame_id = 'base_link'
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in center)
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = 2.0 * radius
    m.color.a = 1.0
    return m


def start_pose(rng, model, kind: str) -> np.ndarray:
    lo, hi = model.lower, model.upper
    if kind == 'zero':
        return np.zeros(6)
    if kind == 'stretched':
        q = np.zeros(6)
        q[1] = rng.uniform(-np.pi, np.pi)
        q[0] = rng.uniform(lo[0], hi[0])
        q[2:] = rng.normal(scale=rng.choice([1e-4, 1e-3, 1e-2]), size=4)
        return np.clip(q, lo, hi)
    if kind == 'limits':
        q = rng.uniform(lo, hi)
        for j in rng.choice(6, size=int(rng.integers(1, 4)), replace=False):
            gap = rng.choice([0.0, 1e-4, 1e-2])
            q[j] = lo[j] + gap if rng.uniform() < 0.5 else hi[j] - gap
        return np.clip(q, lo, hi)
    return rng.uniform(lo, hi)


def obstacles_near(rng, checker: SafetyChecker, q: np.ndarray, n: int):
    """Spheres next to random links of q, each clear of q by margin + 0.2-5 mm."""
    origins = checker.frame_origins(q)[0]
    markers = []
    while len(markers) < n:
        i = int(rng.integers(1, origins.shape[0] - 1))
        on_link = origins[i] + rng.uniform() * (origins[i + 1] - origins[i])
        r = rng.uniform(0.003, 0.012)
        d = rng.normal(size=3)
        gap = checker.margin + rng.uniform(2e-4, 5e-3)
        c = on_link + d / np.linalg.norm(d) * (checker.radius + r + gap)
        mk = sphere_marker(c, r, len(markers) + 1)
        if checker.clearance(q[None], solids_from_markers([mk]))[0] >= checker.margin + 1e-4:
            markers.append(mk)
    return MarkerArray(markers=markers)


def random_commands(rng, model, checker, q0, kinds):
    """Return a list of segments (kind, duration s, payload)."""
    tip0 = checker.frame_origins(q0)[0, -1]
    out = []
    for kind in kinds:
        dur = float(rng.uniform(0.05, 0.2))
        if kind == 'twist':
            d = rng.normal(size=3)
            speed = 0.02 * rng.choice([0.3, 1.0, 2.0])
            out.append(('twist', dur, d / np.linalg.norm(d) * speed))
        elif kind == 'target':
            q = np.clip(q0 + rng.normal(scale=0.02, size=6), model.lower, model.upper)
            goal = checker.frame_origins(q)[0, -1]
            if rng.uniform() >= 0.8:            # maybe unreachable
                goal = tip0 + rng.normal(scale=0.01, size=3)
            out.append(('target', dur, goal))
        else:
            wave = (rng.normal(size=3), float(rng.uniform(0.5, 3.0)))
            out.append(('master', max(dur, 0.15), wave))
    return out


def run_scenario(rng, model, checker: SafetyChecker, kind: str,
                 config: TeleopConfig | None = None) -> Outcome:
    """
    Run one random scenario and check it with the oracle.

    One random scenario: start pose of `kind` ('zero', 'stretched', 'limits', 'obstacles',
    'random'), 1-3 random command segments, then run until idle; checked by the oracle.
    """
    cfg = config or TeleopConfig.for_model(model)
    q0 = start_pose(rng, model, 'random' if kind == 'obstacles' else kind)
    core = TeleopCore(model, cfg)
    core.set_joint_state(q0)
    solids = []
    if kind == 'obstacles' or rng.uniform() < 0.15:
        markers = obstacles_near(rng, checker, q0, int(rng.integers(1, 4)))
        specs, rejected = marker_array_to_specs(markers, topics.BASE_FRAME)
        assert not rejected
        core.set_obstacles(obstacles_from_specs(specs))
        solids = solids_from_markers(markers)
    kinds = rng.choice(['twist', 'target', 'master'], size=int(rng.integers(1, 3)))
    segments = random_commands(rng, model, checker, q0, kinds)
    steps, refs = [], []          # refs per segment: (first step, kind, anchor, payload)
    t = 0
    out = Outcome(kind)

    def tip_now():
        return checker.frame_origins(core.q)[0, -1]

    def advance(t):
        for s in core.step(t):
            steps.append(s)
    for seg_kind, dur, payload in segments:
        n = int(dur / 0.01)
        refs.append((len(steps), seg_kind, tip_now(), payload))
        if seg_kind == 'target':
            out.targets += 1
            core.command_target(payload, t + 3_000_000)
        if seg_kind == 'master':
            core.set_clutch(True, t)
            direction, amp = payload
            m0 = rng.normal(scale=0.05, size=3)
            release_at = int(rng.integers(n // 3, n)) if rng.uniform() < 0.5 else -1
        for k in range(n):
            if seg_kind == 'twist' and k % 3 == 0:
                core.command_velocity(payload, t + 2_000_000)
            if seg_kind == 'master':
                if k == release_at:
                    core.set_clutch(False, t + 1_000_000)
                if k == release_at + 5:
                    core.set_clutch(True, t + 1_000_000)
                for j in range(5):          # 500 Hz master samples, hand motion plus 9 Hz tremor
                    ts = t + j * 2_000_000 + 500_000
                    tau = ts * 1e-9
                    hand = direction * amp * 0.01 * np.sin(2.0 * tau)
                    m = m0 + hand + 3e-4 * np.sin(2 * np.pi * 9 * tau)
                    core.command_master(m, ts)
            t += PERIOD_NS
            advance(t)
        if seg_kind == 'target' and core.idle and np.linalg.norm(tip_now() - payload) < 1e-3:
            out.reached += 1
        if seg_kind == 'master':
            core.set_clutch(False, t)
    for _ in range(60):                      # let it come to rest (a long joint motion may not)
        if core.idle:
            break
        t += PERIOD_NS
        advance(t)
    out.at_rest = core.idle
    if len(steps) < 2:
        return out
    Q = np.array([s.q for s in steps])
    times = np.array([s.t_ns for s in steps]) * 1e-9
    report = checker.check(times, Q, solids)
    out.violations += report.violations
    tips = checker.frame_origins(Q)[:, -1]
    speed = np.linalg.norm(np.diff(tips, axis=0), axis=1) / np.diff(times)
    out.worst_speed_ratio = float(speed.max() / cfg.max_tip_speed)
    if out.worst_speed_ratio > CAP_TOL:
        k = int(np.argmax(speed))
        out.violations.append(('tip_speed', k + 1, steps[k + 1].reason, float(speed[k]),
                               cfg.max_tip_speed))
    bounds = [r[0] for r in refs[1:]] + [len(steps)]
    step_dir = np.diff(tips, axis=0)
    prev = None                               # the previous segment's line (anchor, unit), if any
    for (first, seg_kind, anchor, payload), last in zip(refs, bounds):
        if seg_kind == 'master':
            prev = None
            continue
        u = payload if seg_kind == 'twist' else payload - anchor
        if not np.linalg.norm(u):
            prev = None
            continue
        u = u / np.linalg.norm(u)
        # braking: the steps that still run along the previous line (none after a master
        # segment or a start from rest)
        j = first
        while prev is not None and 0 < j < last:
            d = step_dir[j - 1]
            n = float(np.linalg.norm(d))
            if n <= 1e-12 or float(d @ prev[1]) < 0.9999 * n:
                break
            j += 1
        if j > first and prev is not None:
            if not _on_line(out, steps, tips, first, j, *prev):
                continue
        start = tips[j - 1] if j > first else anchor
        goal = None
        if seg_kind == 'target':
            # an unreachable goal: the tip must run straight to where it stopped instead
            reachable = all(steps[k].reason != UNREACHABLE for k in range(j, last))
            goal = payload if reachable else tips[last - 1]
            u = _unit(goal - start)
        if not _on_line(out, steps, tips, j, last, start, u, goal):
            continue
        prev = (start, u)
    out.setpoints = len(steps)
    return out
