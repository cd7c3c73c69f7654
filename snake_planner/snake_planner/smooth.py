"""One smooth motion through a plan's via configurations, at rest only at its ends (no rclpy).

The planner (planning.plan) stops at every waypoint: one rest-to-rest cycloid per segment.
This module joins the same waypoints (m, n) with one curve and one time law, the paper's
"one cycloid over the whole path" (ROBOT.md, Section 3.3.1):

- Geometry: a natural cubic spline q(u), u in [0, 1], through every waypoint, over a
  time-like chord parameter (knot spacing from each segment's own shortest cycloid
  duration, blended towards the cycloid's own spacing by a searched alpha; Curve.through,
  best_spacing). It is C2: q'' is continuous and piecewise linear, q''' piecewise
  constant. Joints whose waypoints are all equal stay exactly constant (the spline is fitted
  to q - q_0). Position limits are checked at the analytic extrema of every cubic piece;
  a curve that leaves them is refused (SmoothError 'position_limits').
- Timing: u(t) = s(t / T) with the cycloid s(tau) = tau - sin(2 pi tau) / (2 pi). With
  s' = 1 - cos(2 pi tau), s'' = 2 pi sin(2 pi tau) (derivatives in tau),

      qd = q'(u) s' / T,    qdd = (q''(u) s'^2 + q'(u) s'') / T^2,

  so velocity scales with 1/T and acceleration with 1/T^2, and both vanish at tau = 0 and 1
  (s' = s'' = 0): rest at the ends only. The shortest T meeting every limit is
  T = max_j max(F_j / v_j, sqrt(G_j / a_j)) with F_j = max |q'_j s'| and G_j = max
  |q''_j s'^2 + q'_j s''| over tau. Both are taken on a uniform tau grid of N + 1 points
  and padded by the Lipschitz bound: between grid points (spacing 1/N) a function with
  |f'| <= L exceeds its grid maximum by at most L / (2 N). Here
  |d/dtau (q' s')| <= 4 Q2 + 2 pi Q1 and |d/dtau (q'' s'^2 + q' s'')| <= 8 Q3 + 12 pi Q2
  + 4 pi^2 Q1 with Q1, Q2, Q3 the exact maxima of |q'|, |q''|, |q'''| over u (per joint).
  So the padded T provably respects every limit; N is chosen so that the padding costs at
  most `timing_tolerance` (relative) of T.
- Collision: the curve is cut at every knot and then into equal steps per knot interval
  so that the curve deviates from the straight joint-space chord between consecutive
  samples by at most e_j = max|q''_j| h^2 / 8 (max |q''_j| on an interval of one cubic piece
  is at one of its ends). No link point of the curve's configuration is farther than
  sum_j w_j e_j = CollisionWorld.displacement_bound(e) (m, base_link) from the same point
  at the chord's configuration, so every chord is swept (CollisionWorld.sweep, proven
  between samples) with the margin raised by the deviation bound `deviation_m`; the whole
  curve then keeps clearance >= margin.
- Streaming (what planner_node uses of timing.Trajectory): SmoothTrajectory has duration,
  start, end, pieces, piece_at, evaluate, sample and stop_at (a timing.Stop law on u, so the
  stop stays on the verified curve; its proven bound is in _stop_duration). The straight
  pieces of timing.Trajectory cannot carry a curve without stopping at every corner, so no
  conversion to one is offered; instead `then(a, b)` joins any two motions (Chain when one
  is smooth) and `rest_is_clear(world, motion, t)` replaces planner_node's line sweeps of
  the rest of a running motion. Sampling (sample_times) keeps every via time and piece
  boundary and drops grid times closer than dt / 4 to them (nanosecond stamps).
- Profiles (planner_node's parameter `profile`): timed_plan(world, plan, profile) gives a
  plan's motion as 'stop_at_via_points' (as planned) or 'smooth' (smooth_plan), falling
  back to the first, with the reason, when smoothing refuses.

Times in s, positions in m (insertion) or rad, configurations ordered as model.joint_names.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import cached_property
from typing import Sequence

import numpy as np
from scipy.interpolate import CubicSpline, PPoly
from snake_description.model import RobotModel
from snake_description.types import SampledTrajectory

from .collision import CollisionWorld, link_label
from .planning import Plan
from .timing import MIN_SPACING, Cycloid, Stop, Trajectory, cycloid_duration

TWO_PI = 2.0 * math.pi
REASONS = ('too_few_waypoints', 'position_limits', 'collision')


class SmoothError(Exception):
    """The smooth motion was refused; the caller keeps the per-segment plan. reason: one of
    REASONS; joint: the joint index ('position_limits', else -1); u: the curve parameter of
    the failure (nan if none); interval: the waypoint interval (i: from waypoint i to i + 1
    of the fitted curve) holding u (-1 if none); link, obstacle: where a sweep failed ('' if
    none); distance_m: the smallest clearance found there (m, nan if not applicable)."""

    def __init__(self, reason: str, message: str, joint: int = -1, u: float = math.nan, interval: int = -1,
                 link: str = '', obstacle: str = '', distance_m: float = math.nan):
        super().__init__(message)
        if reason not in REASONS:
            raise ValueError(f'unknown smoothing failure reason {reason!r}')
        self.reason = reason
        self.joint = int(joint)
        self.u = float(u)
        self.interval = int(interval)
        self.link = link
        self.obstacle = obstacle
        self.distance_m = float(distance_m)


def cycloid_law(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s, s', s'' of the cycloid at tau in [0, 1] (derivatives with respect to tau)."""
    w = TWO_PI * np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    return w / TWO_PI - np.sin(w) / TWO_PI, 1.0 - np.cos(w), TWO_PI * np.sin(w)


def cycloid_inverse(u: np.ndarray) -> np.ndarray:
    """tau in [0, 1] with s(tau) = u (s is strictly increasing), by bisection to 1e-16."""
    u = np.asarray(u, dtype=float)
    lo, hi = np.zeros_like(u), np.ones_like(u)
    for _ in range(56):
        mid = 0.5 * (lo + hi)
        below = cycloid_law(mid)[0] < u
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return 0.5 * (lo + hi)


def _roots(p: PPoly) -> np.ndarray:
    """The real roots of a scalar piecewise polynomial inside its breakpoints (pieces that
    vanish identically, reported as nan by scipy, contribute nothing: the knots cover them)."""
    r = np.asarray(p.roots(extrapolate=False), dtype=float).reshape(-1)
    return r[np.isfinite(r)]


def _abs_max(p: PPoly, x: np.ndarray) -> np.ndarray:
    """max over [x[0], x[-1]] of |p| per column (n,): at the knots and the roots of p'."""
    cand = [x]
    dp = p.derivative()
    for j in range(p.c.shape[2]):
        cand.append(_roots(PPoly(dp.c[:, :, j], x)))
    u = np.unique(np.concatenate(cand))
    return np.max(np.abs(p(u)), axis=0)


@dataclass(frozen=True)
class Curve:
    """The geometric path q(u), u in [0, 1]: a natural cubic spline through `waypoints`
    (m, n) at the parameters `knots` (m,) (strictly increasing, 0 and 1 at the ends)."""

    waypoints: np.ndarray
    knots: np.ndarray
    spline: CubicSpline

    @classmethod
    def through(cls, waypoints: np.ndarray, velocity_limit: np.ndarray, acceleration_limit: np.ndarray,
                alpha: float) -> 'Curve':
        """The curve through the distinct consecutive waypoints (m, n) (repeats dropped by
        the caller). With c_k the cumulative rest-to-rest cycloid duration of the segments
        (timing.cycloid_duration, s) normalised to [0, 1], knot k is
        u_k = (1 - alpha) c_k + alpha s(c_k): alpha = 0 spaces the knots by that time,
        alpha -> 1 as the one cycloid passes them when it spends the same share of time
        (strictly increasing for alpha in [0, 1))."""
        W = np.asarray(waypoints, dtype=float)
        step = np.array([cycloid_duration(d, velocity_limit, acceleration_limit) for d in np.diff(W, axis=0)])
        c = np.concatenate([[0.0], np.cumsum(step)]) / np.sum(step)
        knots = (1.0 - alpha) * c + alpha * cycloid_law(c)[0]
        knots[0], knots[-1] = 0.0, 1.0
        return cls(W, knots, CubicSpline(knots, W - W[0], axis=0, bc_type='natural'))

    def interval(self, u: float) -> int:
        """The index i of the knot interval [u_i, u_i+1] holding u."""
        return int(np.clip(np.searchsorted(self.knots, u, side='right') - 1, 0, self.knots.size - 2))

    def __call__(self, u: np.ndarray, nu: int = 0) -> np.ndarray:
        """q (nu = 0) or its nu-th derivative in u at u (K,): (K, n)."""
        u = np.clip(np.atleast_1d(np.asarray(u, dtype=float)), 0.0, 1.0)
        value = self.spline(u, nu)
        return value + self.waypoints[0] if nu == 0 else value

    def derivative_maxima(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact max over u of |q'|, |q''|, |q'''| per joint (n,) each."""
        d1 = self.spline.derivative(1)
        q2 = np.max(np.abs(self.spline(self.knots, 2)), axis=0)         # q'' piecewise linear
        q3 = np.max(np.abs(self.spline.c[0]), axis=0) * 6.0             # q''' = 6 c0 per piece
        return _abs_max(d1, self.knots), q2, q3

    @cached_property
    def _bend_roots(self) -> np.ndarray:
        """Every root of every q''_j (where |q'_j| can peak inside a piece), sorted."""
        d2 = self.spline.derivative(2)
        return np.unique(np.concatenate([_roots(PPoly(d2.c[:, :, j], self.knots))
                                         for j in range(self.waypoints.shape[1])] + [[]]))

    def maxima_on(self, u0: float, u1: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact max over [u0, u1] of |q'| and |q''| per joint (n,): q'' is piecewise linear
        (peaks at the ends or knots), |q'| peaks there or at a root of q''."""
        def inner(x: np.ndarray) -> np.ndarray:
            return x[(x > u0) & (x < u1)]

        u_k = np.concatenate([[u0, u1], inner(self.knots)])
        u_r = np.concatenate([u_k, inner(self._bend_roots)])
        return np.max(np.abs(self(u_r, 1)), axis=0), np.max(np.abs(self(u_k, 2)), axis=0)

    def extent(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(min, max) per joint (n,) over u in [0, 1] and the parameters (n,) where they
        occur, from the knots and the roots of q' on every piece."""
        d1 = self.spline.derivative(1)
        lo, hi = np.empty(self.waypoints.shape[1]), np.empty(self.waypoints.shape[1])
        ulo, uhi = np.empty_like(lo), np.empty_like(hi)
        for j in range(self.waypoints.shape[1]):
            u = np.unique(np.concatenate([self.knots, _roots(PPoly(d1.c[:, :, j], self.knots))]))
            q = self(u)[:, j]
            lo[j], hi[j], ulo[j], uhi[j] = q.min(), q.max(), u[np.argmin(q)], u[np.argmax(q)]
        return lo, hi, ulo, uhi


GRID = 4096     # tau intervals of the first grid (the only one in the knot-spacing search)


def best_spacing(W: np.ndarray, velocity_limit: np.ndarray, acceleration_limit: np.ndarray,
                 alpha_max: float = 0.98, iterations: int = 14) -> Curve:
    """The curve through W (m, n) whose knot spacing alpha (Curve.through) gives the
    shortest proven duration on the first grid (shortest_duration without refinement):
    golden-section search over [0, alpha_max] (a heuristic: the
    duration need not be unimodal in alpha; every result is timed and verified anyway)."""
    g = (math.sqrt(5.0) - 1.0) / 2.0
    cost = {}

    def f(alpha: float) -> float:
        if alpha not in cost:
            curve = Curve.through(W, velocity_limit, acceleration_limit, alpha)
            cost[alpha] = shortest_duration(curve, velocity_limit, acceleration_limit, refine=False)
        return cost[alpha]

    lo, hi = 0.0, alpha_max
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    for _ in range(iterations):
        if f(x1) <= f(x2):
            hi, x2 = x2, x1
            x1 = hi - g * (hi - lo)
        else:
            lo, x1 = x1, x2
            x2 = lo + g * (hi - lo)
    f(0.0)
    return Curve.through(W, velocity_limit, acceleration_limit, min(cost, key=cost.get))


def shortest_duration(curve: Curve, velocity_limit: np.ndarray, acceleration_limit: np.ndarray,
                      tolerance: float = 1e-3, max_grid: int = 400_000, refine: bool = True) -> float:
    """Shortest T (s) of u = s(t / T) along `curve` that provably keeps every joint within
    its velocity and acceleration limit (grid maximum + Lipschitz padding, module doc); the
    padding is at most `tolerance` of T unless that needs more than `max_grid` intervals
    (refine=False: the GRID-interval bound only, still proven, possibly longer)."""
    Q1, Q2, Q3 = curve.derivative_maxima()
    Lf = 4.0 * Q2 + TWO_PI * Q1
    Lg = 8.0 * Q3 + 6.0 * TWO_PI * Q2 + TWO_PI ** 2 * Q1

    def bound(N: int) -> tuple[float, float]:
        tau = np.linspace(0.0, 1.0, N + 1)
        u, sd, sdd = cycloid_law(tau)
        d1, d2 = curve(u, 1), curve(u, 2)
        F = np.max(np.abs(d1 * sd[:, None]), axis=0)
        G = np.max(np.abs(d2 * (sd * sd)[:, None] + d1 * sdd[:, None]), axis=0)
        T_grid = float(max(np.max(F / velocity_limit), math.sqrt(np.max(G / acceleration_limit))))
        T_safe = float(max(np.max((F + Lf / (2 * N)) / velocity_limit),
                           math.sqrt(np.max((G + Lg / (2 * N)) / acceleration_limit))))
        return T_grid, T_safe

    T_grid, T_safe = bound(GRID)
    if refine and T_safe > T_grid * (1.0 + tolerance) and T_grid > 0:
        need = max(np.max(Lf / velocity_limit) / (2 * tolerance * T_grid),
                   np.max(Lg / acceleration_limit) / (2 * tolerance * T_grid * T_grid))
        N = int(min(max_grid, max(GRID, math.ceil(need))))
        T_grid, T_safe = bound(N)
    return T_safe


@dataclass(frozen=True)
class CurvePiece:
    """u(t) = law(t - t0 + offset) for t in [t0, t0 + duration] (global times, s). law: a
    timing.Cycloid (the whole-path law) or timing.Stop; it returns u, du/dt (1/s) and
    d2u/dt2 (1/s^2), exactly as timing.Piece uses them for its straight lines."""

    law: object
    t0: float
    duration: float
    offset: float = 0.0

    @property
    def t1(self) -> float:
        return self.t0 + self.duration

    def u(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """u, du/dt, d2u/dt2 at global times t (K,)."""
        u, ud, udd = self.law(np.asarray(t, dtype=float) - self.t0 + self.offset)
        return np.atleast_1d(u), np.atleast_1d(ud), np.atleast_1d(udd)


class SmoothTrajectory:
    """q(t) = curve(u(t)) along consecutive CurvePieces from t = 0 (s); before 0 the start,
    after the end the end, at rest. via_times (m,): for the whole-path motion (`whole`),
    when each waypoint of the curve is passed (s); empty for stops."""

    def __init__(self, joint_names: Sequence[str], curve: Curve, pieces: Sequence[CurvePiece],
                 via_times: np.ndarray = np.empty(0)):
        if not pieces:
            raise ValueError('a SmoothTrajectory needs at least one piece')
        self.joint_names = tuple(joint_names)
        self.curve = curve
        self.pieces = tuple(pieces)
        self.via_times = np.array(via_times, dtype=float)
        self._t1 = np.array([p.t1 for p in self.pieces])
        self._u0 = float(self.pieces[0].u(np.array([self.pieces[0].t0]))[0][0])
        self._u1 = float(self.pieces[-1].u(np.array([self.pieces[-1].t1]))[0][0])

    @classmethod
    def whole(cls, joint_names: Sequence[str], curve: Curve, duration: float) -> 'SmoothTrajectory':
        """The whole curve under one cycloid of `duration` s: u(t) = s(t / duration)."""
        via_times = duration * cycloid_inverse(curve.knots)
        via_times[0], via_times[-1] = 0.0, duration
        return cls(joint_names, curve, [CurvePiece(Cycloid(duration), 0.0, duration)], via_times)

    @property
    def duration(self) -> float:
        return float(self._t1[-1])

    @property
    def start(self) -> np.ndarray:
        return self.curve(self._u0)[0]

    @property
    def end(self) -> np.ndarray:
        return self.curve(self._u1)[0]

    def piece_at(self, t: float) -> int | None:
        """Index of the piece running at time t (s), None before 0 or after the end."""
        if t < 0.0 or t > self._t1[-1]:
            return None
        return int(min(np.searchsorted(self._t1, t, side='left'), len(self.pieces) - 1))

    def _u(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        u, ud, udd = np.full(t.size, self._u1), np.zeros(t.size), np.zeros(t.size)
        u[t <= 0.0] = self._u0
        idx = np.minimum(np.searchsorted(self._t1, t, side='left'), len(self.pieces) - 1)
        inside = (t > 0.0) & (t < self._t1[-1])
        for i in np.unique(idx[inside]):
            sel = inside & (idx == i)
            u[sel], ud[sel], udd[sel] = self.pieces[i].u(t[sel])
        return u, ud, udd

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd (K, n) at times t (K,) s: q = curve(u), qd = q'(u) du/dt,
        qdd = q''(u) (du/dt)^2 + q'(u) d2u/dt2."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        u, ud, udd = self._u(t)
        d1 = self.curve(u, 1)
        q = self.curve(u)
        return q, d1 * ud[:, None], self.curve(u, 2) * (ud * ud)[:, None] + d1 * udd[:, None]

    def sample(self, dt: float) -> SampledTrajectory:
        """Samples every dt s from 0, plus every via time, piece boundary and the end
        (sample_times)."""
        return _sampled(self, dt)

    def _stop_duration(self, u0: float, ud0: float, v: np.ndarray, a: np.ndarray) -> float | None:
        """Shortest Stop duration Ts (s) from u0 at du/dt = ud0 > 0 that provably keeps the
        limits, or None. The stop covers [u0, u0 + ud0 Ts / 2] with 0 <= du/dt <= ud0 and
        |d2u/dt2| <= ud0 pi / (2 Ts), so |qd_j| <= V_j ud0 and |qdd_j| <= A_j ud0^2
        + V_j ud0 pi / (2 Ts) with V_j, A_j the exact maxima of |q'_j|, |q''_j| there."""
        Ts = 0.0
        for _ in range(60):
            u1 = u0 + 0.5 * ud0 * Ts
            if u1 > self._u1:
                return None
            V, A = self.curve.maxima_on(u0, u1)
            room = a - A * ud0 * ud0
            if np.any(V * ud0 > v) or np.any(room <= 0.0):
                return None
            need = float(np.max(math.pi * V * ud0 / (2.0 * room)))
            if 0.0 < Ts and need <= Ts:
                return Ts
            Ts = 1.001 * need
        return None

    def stop_at(self, t: float, model: RobotModel, search_steps: int = 200):
        """A motion from time t (re-based to 0) that comes to rest on the same curve within
        the limits; position and velocity at its start equal this motion's at t.

        A `Stop` on u from t when its proven bound (_stop_duration) holds; otherwise the
        current motion continues to the first of `search_steps` later instants of the
        running piece where it holds; without one, the rest of this motion (it ends at
        rest). At rest (before the start, at or after the end): a timing.Trajectory without
        pieces at the current position."""
        i = self.piece_at(t)
        q, qd, _ = self.evaluate(np.array([t]))
        if i is None or not np.any(qd[0]):
            return Trajectory(self.joint_names, q[0], [])
        p = self.pieces[i]
        if not isinstance(p.law, Stop):
            for t_switch in np.linspace(t, p.t1, search_steps + 1)[:-1]:
                u, ud, _ = p.u(np.array([t_switch]))
                u, ud = float(u[0]), float(ud[0])
                Ts = self._stop_duration(u, ud, model.velocity_limit, model.acceleration_limit)
                if Ts is not None:
                    head = [CurvePiece(p.law, 0.0, t_switch - t, t - p.t0 + p.offset)] if t_switch > t else []
                    stop = CurvePiece(Stop(u, ud, Ts), t_switch - t, Ts)
                    return SmoothTrajectory(self.joint_names, self.curve, head + [stop])
        rest = [CurvePiece(p.law, 0.0, p.t1 - t, t - p.t0 + p.offset)]
        rest += [CurvePiece(r.law, r.t0 - t, r.duration, r.offset) for r in self.pieces[i + 1:]]
        return SmoothTrajectory(self.joint_names, self.curve, rest)

    def is_clear_from(self, world: CollisionWorld, t: float, deviation_fraction: float = 0.1) -> bool:
        """Whether the rest of the motion from time t (s) provably keeps world.margin (the
        chord sweeps of `verify`, restricted to the curve still ahead)."""
        u_now = float(self._u(np.array([float(t)]))[0][0])
        if u_now >= self._u1 or not world.obstacles:
            return True
        deviation = _deviation(world, deviation_fraction)
        u = chord_parameters(world, self.curve, deviation)
        u = np.concatenate([[u_now], u[(u > u_now) & (u < self._u1)], [self._u1]])
        Q = self.curve(u)
        return all(s.ok for s in _strict(world, deviation).sweep_many(list(zip(Q[:-1], Q[1:]))))


class Chain:
    """`first` then `second` (s), which starts where `first` ends (position and velocity):
    a pre-empting or stopping prefix followed by a new motion. Each is a timing.Trajectory,
    a SmoothTrajectory or a Chain; the interface is the one planner_node streams from."""

    def __init__(self, first, second):
        self.first, self.second = first, second
        self.joint_names = first.joint_names

    @property
    def duration(self) -> float:
        return self.first.duration + self.second.duration

    @property
    def start(self) -> np.ndarray:
        return self.first.start

    @property
    def end(self) -> np.ndarray:
        return self.second.end

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qd, qdd (K, n) at times t (K,) s."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        d = self.first.duration
        head = t <= d
        out = [np.empty((t.size, len(self.joint_names))) for _ in range(3)]
        for sel, part, shift in ((head, self.first, 0.0), (~head, self.second, d)):
            if np.any(sel):
                for o, v in zip(out, part.evaluate(t[sel] - shift)):
                    o[sel] = v
        return out[0], out[1], out[2]

    def sample(self, dt: float) -> SampledTrajectory:
        """Samples every dt s from 0, plus the junction, both parts' marks (via times,
        piece boundaries) and the end (sample_times)."""
        return _sampled(self, dt)

    def stop_at(self, t: float, model: RobotModel):
        """The running part's stop_at (t re-based to it)."""
        d = self.first.duration
        return self.first.stop_at(t, model) if t <= d else self.second.stop_at(t - d, model)


def _marks(motion) -> np.ndarray:
    """The times (s) a sampling of `motion` must hold: 0, the end, every piece boundary and
    (smooth motions) every via time; a Chain's parts shifted to its clock."""
    if isinstance(motion, Chain):
        return np.concatenate([_marks(motion.first), motion.first.duration + _marks(motion.second)])
    extra = motion.via_times if isinstance(motion, SmoothTrajectory) else np.empty(0)
    return np.concatenate([[0.0, motion.duration], [p.t1 for p in motion.pieces], extra])


def sample_times(duration: float, dt: float, marks: np.ndarray) -> np.ndarray:
    """Every dt s from 0 and the `marks` (s, within [0, duration]), increasing; grid times
    closer than dt / 4 to a mark are dropped, marks closer than MIN_SPACING merged. In a
    message the times are whole nanoseconds: two samples of a moving motion a few microseconds apart would make its finite-difference
    velocities and accelerations (what a subscriber checks) wrong by far more than their
    real change; dt / 4 keeps that rounding below 1e-6 of the velocity for dt >= 2 ms."""
    if dt <= 0:
        raise ValueError(f'dt must be positive, got {dt}')
    marks = np.unique(np.clip(np.asarray(marks, dtype=float), 0.0, duration))
    grid = np.arange(0.0, duration, dt)
    i = np.clip(np.searchsorted(marks, grid), 1, marks.size - 1) if marks.size > 1 else np.zeros(grid.size, int)
    near = np.minimum(np.abs(grid - marks[i]), np.abs(grid - marks[np.maximum(i - 1, 0)]))
    t = np.unique(np.concatenate([grid[near >= 0.25 * dt], marks]))
    # marks within MIN_SPACING of the next one would round onto the same nanosecond in a
    # message: keep the later one (so the end stays), as Trajectory.sample does
    return t[np.append(np.diff(t) >= MIN_SPACING, True)]


def _sampled(motion, dt: float) -> SampledTrajectory:
    t = sample_times(motion.duration, dt, _marks(motion))
    q, qd, qdd = motion.evaluate(t)
    return SampledTrajectory(motion.joint_names, t, q, qd, qdd)


def then(first, second):
    """`first` followed by `second`: Trajectory.then for two timing.Trajectory, else a Chain."""
    if isinstance(first, Trajectory) and isinstance(second, Trajectory):
        return first.then(second)
    return Chain(first, second)


def rest_is_clear(world: CollisionWorld, motion, t: float) -> bool:
    """Whether the rest of `motion` (timing.Trajectory, SmoothTrajectory or Chain) from time
    t (s) provably keeps world.margin: straight pieces by their line sweeps (as planner_node
    checks them), curves by SmoothTrajectory.is_clear_from."""
    if isinstance(motion, Chain):
        d = motion.first.duration
        if t > d:
            return rest_is_clear(world, motion.second, t - d)
        return rest_is_clear(world, motion.first, t) and rest_is_clear(world, motion.second, 0.0)
    if isinstance(motion, SmoothTrajectory):
        return motion.is_clear_from(world, t)
    i = motion.piece_at(t)
    if i is None:
        return True
    q_now = motion.evaluate(np.array([t]))[0][0]
    lines = [(q_now, motion.pieces[i].line()[1])] + [p.line() for p in motion.pieces[i + 1:]]
    return all(r.ok for r in world.sweep_many(lines))


@dataclass(frozen=True)
class SmoothReport:
    """build_time_s: time to fit, time and verify the motion; duration_s (s);
    min_clearance_m: the smallest exact clearance at the checked curve samples and where
    (min_clearance_link, min_clearance_obstacle, min_clearance_u); the whole curve is proven
    to keep >= margin_m; deviation_m: the chord deviation bound the sweeps added to the
    margin (m); chords: straight segments swept; sweep_samples: configurations the sweeps checked;
    reshapes: refits needed (smooth_plan); inserted: knots added on the plan's segments;
    peak_velocity_fraction, peak_acceleration_fraction (n,): peak |qd| / v_max and
    |qdd| / a_max per joint on 20001 uniform samples (<= speed_scale)."""

    build_time_s: float
    duration_s: float
    min_clearance_m: float
    min_clearance_link: str
    min_clearance_obstacle: str
    min_clearance_u: float
    margin_m: float
    deviation_m: float
    chords: int
    sweep_samples: int
    reshapes: int
    inserted: int
    peak_velocity_fraction: np.ndarray
    peak_acceleration_fraction: np.ndarray

    def values(self) -> dict:
        """The report as flat key/value pairs (SI units), for a status message."""
        return {
            'smooth_build_time_s': self.build_time_s, 'smooth_duration_s': self.duration_s,
            'smooth_min_clearance_m': self.min_clearance_m, 'smooth_min_clearance_link': self.min_clearance_link,
            'smooth_min_clearance_obstacle': self.min_clearance_obstacle,
            'smooth_min_clearance_u': self.min_clearance_u, 'smooth_margin_m': self.margin_m,
            'smooth_deviation_m': self.deviation_m, 'smooth_chords': self.chords,
            'smooth_sweep_samples': self.sweep_samples, 'smooth_reshapes': self.reshapes,
            'smooth_inserted': self.inserted,
            'smooth_peak_velocity_fraction': [float(v) for v in self.peak_velocity_fraction],
            'smooth_peak_acceleration_fraction': [float(v) for v in self.peak_acceleration_fraction],
        }


def distinct_waypoints(waypoints: np.ndarray, tol: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """(W, index): the waypoints (m, n) without consecutive repeats (|dq|_inf <= tol m or
    rad), and for every input waypoint the index of its row in W."""
    W = np.asarray(waypoints, dtype=float)
    keep = np.concatenate([[True], np.max(np.abs(np.diff(W, axis=0)), axis=1) > tol])
    return W[keep], np.cumsum(keep) - 1


def smooth_trajectory(model: RobotModel, waypoints: np.ndarray, speed_scale: float = 1.0,
                      timing_tolerance: float = 1e-3) -> SmoothTrajectory:
    """The shortest cycloid-timed spline motion through the configurations `waypoints`
    (m, n) within speed_scale * every joint's velocity and acceleration limit and inside the
    position limits. Raises SmoothError ('too_few_waypoints', 'position_limits')."""
    if not 0.0 < speed_scale <= 1.0:
        raise ValueError(f'speed_scale must be in (0, 1], got {speed_scale}')
    W = np.asarray(waypoints, dtype=float)
    if W.ndim == 2 and W.shape[1] == model.n_joints and W.shape[0] >= 1:
        W, _ = distinct_waypoints(W)
    if W.ndim != 2 or W.shape[1] != model.n_joints or W.shape[0] < 2:
        raise SmoothError('too_few_waypoints', f'a smooth motion needs at least two distinct {model.n_joints}-joint '
                                               f'waypoints, got shape {np.shape(waypoints)}')
    v, a = speed_scale * model.velocity_limit, speed_scale * model.acceleration_limit
    curve = best_spacing(W, v, a)
    lo, hi, ulo, uhi = curve.extent()
    below, above = lo < model.lower, hi > model.upper
    if np.any(below | above):
        j = int(np.argmax(below | above))
        value, u = (lo[j], ulo[j]) if below[j] else (hi[j], uhi[j])
        raise SmoothError('position_limits', f'the spline leaves the limits of {model.joint_names[j]}: '
                                             f'{value:.6g} at u = {u:.4f} outside [{model.lower[j]:.6g}, '
                                             f'{model.upper[j]:.6g}]', j, u, curve.interval(u))
    return SmoothTrajectory.whole(model.joint_names, curve, shortest_duration(curve, v, a, timing_tolerance))


def chord_parameters(world: CollisionWorld, curve: Curve, deviation_m: float) -> np.ndarray:
    """Curve parameters (increasing, every knot included) such that between consecutive ones
    the curve's configurations stay within deviation_m (m, any link point, base_link) of the
    straight joint-space chord: sum_j w_j max|q''_j| h^2 / 8 <= deviation_m per step h."""
    k = curve.knots
    d2 = np.abs(curve(k, 2))
    bend = np.array([world.displacement_bound(np.maximum(d2[i], d2[i + 1])) for i in range(k.size - 1)])
    h = np.diff(k)
    steps = np.maximum(1, np.ceil(h * np.sqrt(bend / (8.0 * deviation_m)))).astype(int)
    parts = [np.linspace(k[i], k[i + 1], steps[i] + 1)[:-1] for i in range(k.size - 1)]
    return np.concatenate(parts + [[1.0]])


def _deviation(world: CollisionWorld, fraction: float) -> float:
    """The chord deviation bound (m): fraction * margin (* link_radius when the margin is 0)."""
    return fraction * (world.margin if world.margin > 0 else world.link_radius)


def _strict(world: CollisionWorld, deviation: float) -> CollisionWorld:
    """The same obstacles with the margin raised by `deviation` m, for the chord sweeps."""
    return CollisionWorld(world.model, world.obstacles, margin=world.margin + deviation, link_radius=world.link_radius)


def verify(world: CollisionWorld, trajectory: SmoothTrajectory, deviation_fraction: float = 0.1):
    """Prove that the whole curve keeps clearance >= world.margin (m). Returns (min exact
    clearance at the curve samples (m), link, obstacle, u, deviation_m, chords, sweep
    samples); raises SmoothError('collision') at the first chord that fails.

    deviation_m = deviation_fraction * margin (or * link_radius when the margin is 0)."""
    curve = trajectory.curve
    deviation = _deviation(world, deviation_fraction)
    u = chord_parameters(world, curve, deviation)
    Q = curve(u)
    if not world.obstacles:
        return math.inf, -1, -1, 0.0, deviation, u.size - 1, 0
    sweeps = _strict(world, deviation).sweep_many(list(zip(Q[:-1], Q[1:])))
    for i, s in enumerate(sweeps):
        if not s.ok:
            where = u[i] + s.s * (u[i + 1] - u[i])
            label = world.obstacles[s.obstacle].label if s.obstacle >= 0 else ''
            raise SmoothError('collision', f'the smooth curve near u = {where:.4f} comes within '
                                           f'{s.distance * 1e3:.2f} mm of obstacle {label} ({link_label(s.link)}); '
                                           f'needed {world.margin * 1e3:.2f} mm + {deviation * 1e3:.3f} mm deviation',
                              u=where, interval=curve.interval(where), link=link_label(s.link), obstacle=label,
                              distance_m=s.distance)
    c = world.clearance(Q)
    i = int(np.argmin(c.distance))
    return (float(c.distance[i]), int(c.link[i]), int(c.obstacle[i]), float(u[i]), deviation, u.size - 1,
            int(sum(s.samples for s in sweeps)))


def smooth_plan(world: CollisionWorld, result: Plan, speed_scale: float = 1.0, deviation_fraction: float = 0.1,
                max_reshapes: int = 12) -> tuple[SmoothTrajectory, np.ndarray, SmoothReport]:
    """The smooth, verified motion through a plan's waypoints (start first), the times (s)
    at which it passes the requested via-points (like Plan.via_times) and its report.

    Reshaping: when the spline leaves the position limits or the margin in the interval
    between two waypoints, points at 1/3 and 2/3 of the straight joint-space segment
    between them (the line the planner swept clear, inside the limits box) are added as
    knots and the curve refitted, at most `max_reshapes` times. Raises the last SmoothError
    when that does not succeed: the caller then keeps result.trajectory."""
    t0 = time.perf_counter()
    model = world.model
    W, index = distinct_waypoints(result.waypoints)
    origin = np.arange(W.shape[0])          # row of W -> distinct waypoint, -1 when inserted
    for attempt in range(max_reshapes + 1):
        try:
            trajectory = smooth_trajectory(model, W, speed_scale)
            clearance, link, obstacle, u, deviation, chords, samples = verify(world, trajectory, deviation_fraction)
            break
        except SmoothError as e:
            if e.reason == 'too_few_waypoints' or attempt == max_reshapes:
                raise
            i = e.interval
            extra = W[i] + np.array([[1.0 / 3.0], [2.0 / 3.0]]) * (W[i + 1] - W[i])
            W = np.vstack([W[:i + 1], extra, W[i + 1:]])
            origin = np.concatenate([origin[:i + 1], [-1, -1], origin[i + 1:]])
    row = np.full(int(origin.max()) + 1, -1)
    row[origin[origin >= 0]] = np.nonzero(origin >= 0)[0]
    via_times = trajectory.via_times[row[index[np.asarray(result.via_index, dtype=int)]]]
    _, qd, qdd = trajectory.evaluate(np.linspace(0.0, trajectory.duration, 20001))
    report = SmoothReport(
        build_time_s=time.perf_counter() - t0, duration_s=trajectory.duration, min_clearance_m=clearance,
        min_clearance_link=link_label(link) if link >= 0 else '',
        min_clearance_obstacle=world.obstacles[obstacle].label if obstacle >= 0 else '', min_clearance_u=u,
        margin_m=world.margin, deviation_m=deviation, chords=chords, sweep_samples=samples,
        reshapes=attempt, inserted=int(np.sum(origin < 0)),
        peak_velocity_fraction=np.max(np.abs(qd), axis=0) / model.velocity_limit,
        peak_acceleration_fraction=np.max(np.abs(qdd), axis=0) / model.acceleration_limit)
    return trajectory, via_times, report


PROFILES = ('stop_at_via_points', 'smooth')   # planner_node's time laws: the paper's, and this module's


@dataclass(frozen=True)
class Timed:
    """A plan's motion as a profile times it. trajectory: timing.Trajectory (rest at every
    via-point) or SmoothTrajectory (rest at the ends only), from the plan's start to its
    end; via_times (s): when it passes each requested via-point (like Plan.via_times);
    profile: the one that ran (PROFILES); values: the plan report's status values, with
    duration_s, min_clearance_*, peak_*_fraction those of this trajectory; refused: the
    SmoothError when 'smooth' was asked for and fell back to 'stop_at_via_points'."""

    trajectory: object
    via_times: np.ndarray
    profile: str
    values: dict
    refused: SmoothError | None = None


def timed_plan(world: CollisionWorld, result: Plan, profile: str, speed_scale: float = 1.0) -> Timed:
    """The plan's motion under `profile`: 'stop_at_via_points' is result.trajectory as
    planned; 'smooth' is smooth_plan (proven limits and clearance against `world`) with the
    values of its report (smooth_*), the per-via-point duration as
    stop_at_via_points_duration_s and, instead of the planned piece, the curve parameter of
    the closest approach (smooth_min_clearance_u). When smooth_plan refuses, the planned
    motion with smooth_refused (its reason) and smooth_refused_message in the values."""
    if profile not in PROFILES:
        raise ValueError(f'profile must be one of {PROFILES}, got {profile!r}')
    values = result.report.values()
    if profile == 'stop_at_via_points':
        return Timed(result.trajectory, result.via_times, profile, values)
    try:
        trajectory, via_times, report = smooth_plan(world, result, speed_scale)
    except SmoothError as e:
        return Timed(result.trajectory, result.via_times, 'stop_at_via_points',
                     {**values, 'smooth_refused': e.reason, 'smooth_refused_message': str(e)}, e)
    del values['min_clearance_segment']
    values.update(report.values())
    values.update({'stop_at_via_points_duration_s': result.report.duration_s, 'duration_s': report.duration_s,
                   'min_clearance_m': report.min_clearance_m, 'min_clearance_link': report.min_clearance_link,
                   'min_clearance_obstacle': report.min_clearance_obstacle,
                   'peak_velocity_fraction': values['smooth_peak_velocity_fraction'],
                   'peak_acceleration_fraction': values['smooth_peak_acceleration_fraction']})
    return Timed(trajectory, via_times, 'smooth', values)
