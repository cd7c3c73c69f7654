"""What the demo measured, as plain arrays (SI units, base_link), and the headline figures
beside the paper's. Everything here is computed from the run's MCAP recording."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from snake_planner.smooth import PROFILES

# The paper's reported figures (Omisore et al. 2020, Sections 4.1-4.4; docs/robot.md).
PAPER = {
    'kinematic_error_mm': '0.37 ± 0.36',
    'reachability_1mm_pct': '92',
    'ik_time_ms': '61',
    'dynamics_time_ms': '57',
    'plan_time_without_avoidance_s': '0.019 ± 0.008',
    'plan_time_with_avoidance_s': '3.576 ± 1.688',
    'motion_duration_s': '≈ 0.623',
    'machine': 'Intel Core i3 2.4 GHz, 2 GB RAM, MATLAB Robotics Toolbox',
}


@dataclass
class IkCase:
    """IK queries on the circle with n via-points, answered over /snake/ik/*."""

    n: int
    targets: np.ndarray          # (n, 3) m
    reached: np.ndarray          # (n, 3) m, FK of the returned solutions (NaN where none)
    solutions: np.ndarray        # (n, 6) joint values (NaN where none)
    solve_time_s: np.ndarray     # (n,) as reported by the node's status
    round_trip_s: np.ndarray     # (n,) request publish -> solution receipt, from recording stamps

    @property
    def error_m(self) -> np.ndarray:
        return np.linalg.norm(self.reached - self.targets, axis=1)


@dataclass
class MotionCase:
    """One planned, torque-queried and executed circle."""

    n: int
    t: np.ndarray                # (N,) s, planned samples
    q: np.ndarray                # (N, 6)
    qd: np.ndarray
    qdd: np.ndarray
    effort: np.ndarray           # (N, 6) N or N·m from /snake/dynamics/torques
    dynamics_time_s: float       # torque node's compute time for the whole trajectory
    plan_time_s: float           # with avoidance (default scene)
    plan_time_free_s: float      # same request, obstacles removed
    executed_t: np.ndarray       # (M,) s, /joint_states while it ran
    executed_q: np.ndarray       # (M, 6)
    clearance_m: np.ndarray      # (M,) nearest link-obstacle distance of executed states
    via_points: np.ndarray       # (n, 3)
    via_index: np.ndarray        # (n,) index of the planned sample nearest each via-point
    plan_values: dict = field(default_factory=dict)
    other_profile: str = ''            # the profile that did not run (study.json)
    other_circle_duration_s: float = float('nan')   # its first-to-last via-point duration, planner core in process
    other_refused: str = ''            # smooth's refusal reason there ('' if none)

    @property
    def profile(self) -> str:
        """The profile planner_node streamed, with smooth's refusal reason if it fell back."""
        refused = self.plan_values.get('smooth_refused')
        return streamed_profile(self.plan_values) + (f' (smooth refused: {refused})' if refused else '')

    @property
    def duration_s(self) -> float:
        """The whole planned motion, from rest at the start pose to rest at the last via-point."""
        return float(self.t[-1] - self.t[0])

    def velocity_bound_s(self, velocity_limit: np.ndarray) -> float:
        """Lower bound on the first-to-last via-point duration for these poses: every joint
        at its velocity limit, no acceleration limit (sum over segments of max_j |dq_j| / v_j)."""
        Qv = self.q[self.via_index]
        return float(np.sum(np.max(np.abs(np.diff(Qv, axis=0)) / velocity_limit, axis=1)))

    @property
    def circle_duration_s(self) -> float:
        """From the first via-point to the last."""
        return float(self.t[self.via_index[-1]] - self.t[self.via_index[0]])


def streamed_profile(values: dict) -> str:
    """The profile planner_node streamed, from its OK status values: 'profile', which only the
    non-default profile reports, else the default (PROFILES[0])."""
    return values.get('profile', PROFILES[0])


def mean_sd(x) -> str:
    x = np.asarray(x, dtype=float)
    return f'{x.mean():.3g} ± {x.std():.2g}'


def headline(ik: list[IkCase], motion: list[MotionCase], velocity_limit: np.ndarray) -> list[tuple[str, str, str]]:
    """(figure, ours, paper) rows for the report's first table."""
    errs = np.concatenate([c.error_m for c in ik])
    ok = np.isfinite(errs)
    times = np.concatenate([c.solve_time_s for c in ik])
    rows = [
        ('mean kinematic error (mm)', mean_sd(errs[ok] * 1e3) if ok.any() else 'none solved',
         PAPER['kinematic_error_mm']),
        ('reachability within 1 mm (%)', f'{100 * np.mean(ok & (np.nan_to_num(errs, nan=1) < 1e-3)):.1f}',
         PAPER['reachability_1mm_pct']),
        ('IK time per point (ms, node-reported, median)', f'{1e3 * np.nanmedian(times):.3f}', PAPER['ik_time_ms']),
    ]
    if motion:
        per_point = [m.dynamics_time_s / len(m.t) for m in motion]
        rows += [
            ('dynamics time per point (ms)', f'{1e3 * np.mean(per_point):.4f}', PAPER['dynamics_time_ms']),
            ('planning time per move (per via-point), no obstacles (s)',
             mean_sd([m.plan_time_free_s / m.n for m in motion]), PAPER['plan_time_without_avoidance_s']),
            ('planning time per move (per via-point), with avoidance (s)',
             mean_sd([m.plan_time_s / m.n for m in motion]), PAPER['plan_time_with_avoidance_s']),
            (f'motion duration, first to last via-point (s), profile {profiles(motion)}',
             ', '.join(f'n={m.n}: {m.circle_duration_s:.3f}' for m in motion), PAPER['motion_duration_s']),
            (f'same requests, profile {_others(motion)} (s, planner core in process)',
             ', '.join(f'n={m.n}: ' + (f'refused ({m.other_refused})' if m.other_refused else
                                       f'{m.other_circle_duration_s:.3f}') for m in motion), 'not reported'),
            ('same poses at full joint speed, no acceleration limit (s, a lower bound)',
             ', '.join(f'n={m.n}: {m.velocity_bound_s(velocity_limit):.3f}' for m in motion),
             'limits not stated'),
            ('motion duration incl. the approach from the start pose (s)',
             ', '.join(f'n={m.n}: {m.duration_s:.3f}' for m in motion), 'not reported'),
            ('minimum executed clearance (mm)',
             f'{1e3 * min(float(np.min(m.clearance_m)) for m in motion):.2f}', 'not reported'),
        ]
    return rows


def profiles(motion: list[MotionCase]) -> str:
    """The streamed profile(s): one name when every case ran the same."""
    names = list(dict.fromkeys(m.profile for m in motion))
    return names[0] if len(names) == 1 else ', '.join(f'n={m.n}: {m.profile}' for m in motion)


def _others(motion: list[MotionCase]) -> str:
    names = list(dict.fromkeys(m.other_profile or 'not computed' for m in motion))
    return ', '.join(names)
