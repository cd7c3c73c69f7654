"""
The geometric path of a smooth motion: a natural cubic spline q(u), u in [0, 1] (no rclpy).

The spline runs through every waypoint over a time-like chord parameter: knot spacing from
each segment's own shortest cycloid duration (timing.cycloid_duration), blended towards the
spacing at which the one cycloid over the whole path passes them by a factor alpha
(Curve.through; duration.best_spacing searches alpha). It is C2: q'' is continuous and
piecewise linear, q''' piecewise constant. Joints whose waypoints are all equal stay exactly
constant (the spline is fitted to q - q_0). The exact extrema used for limits and bounds come
from the knots and the roots of the derivatives on every cubic piece. Positions in m
(insertion) or rad, ordered as model.joint_names. docs/planning.md has the whole method.

scipy.interpolate is imported where a curve is first fitted or searched, not with this
module: its import costs 0.85 CPU-s, and planner_node with the default profile
(stop_at_via_points) never fits a curve (plan_process imports it ahead for smooth).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from ..timing import cycloid_duration, cycloid_law

if TYPE_CHECKING:
    from scipy.interpolate import CubicSpline, PPoly


def real_roots(p: PPoly) -> np.ndarray:
    """
    Return the real roots of a scalar piecewise polynomial inside its breakpoints.

    Pieces that vanish identically (reported as nan by scipy) contribute nothing: the knots
    cover them.
    """
    r = np.asarray(p.roots(extrapolate=False), dtype=float).reshape(-1)
    return r[np.isfinite(r)]


def abs_max(p: PPoly, x: np.ndarray) -> np.ndarray:
    """Return max over [x[0], x[-1]] of |p| per column (n,): at the knots and the roots of p'."""
    from scipy.interpolate import PPoly
    cand = [x]
    dp = p.derivative()
    for j in range(p.c.shape[2]):
        cand.append(real_roots(PPoly(dp.c[:, :, j], x)))
    u = np.unique(np.concatenate(cand))
    return np.max(np.abs(p(u)), axis=0)


@dataclass(frozen=True)
class Curve:
    """
    The geometric path q(u), u in [0, 1].

    A natural cubic spline through `waypoints` (m, n) at the parameters `knots` (m,)
    (strictly increasing, 0 and 1 at the ends).
    """

    waypoints: np.ndarray
    knots: np.ndarray
    spline: CubicSpline

    @classmethod
    def through(cls, waypoints: np.ndarray, velocity_limit: np.ndarray,
                acceleration_limit: np.ndarray, alpha: float) -> 'Curve':
        """
        Return the curve through the distinct consecutive waypoints (m, n).

        Repeats are dropped by the caller. With c_k the cumulative rest-to-rest cycloid
        duration of the segments (timing.cycloid_duration, s) normalised to [0, 1], knot k
        is u_k = (1 - alpha) c_k + alpha s(c_k): alpha = 0 spaces the knots by that time,
        alpha -> 1 as the one cycloid passes them when it spends the same share of time
        (strictly increasing for alpha in [0, 1)).
        """
        from scipy.interpolate import CubicSpline
        W = np.asarray(waypoints, dtype=float)
        step = np.array([cycloid_duration(d, velocity_limit, acceleration_limit)
                         for d in np.diff(W, axis=0)])
        c = np.concatenate([[0.0], np.cumsum(step)]) / np.sum(step)
        knots = (1.0 - alpha) * c + alpha * cycloid_law(c)[0]
        knots[0], knots[-1] = 0.0, 1.0
        return cls(W, knots, CubicSpline(knots, W - W[0], axis=0, bc_type='natural'))

    def interval(self, u: float) -> int:
        """Return the index i of the knot interval [u_i, u_i+1] holding u."""
        return int(np.clip(np.searchsorted(self.knots, u, side='right') - 1,
                           0, self.knots.size - 2))

    def __call__(self, u: np.ndarray, nu: int = 0) -> np.ndarray:
        """Return q (nu = 0) or its nu-th derivative in u at u (K,): (K, n)."""
        u = np.clip(np.atleast_1d(np.asarray(u, dtype=float)), 0.0, 1.0)
        value = self.spline(u, nu)
        return value + self.waypoints[0] if nu == 0 else value

    def derivative_maxima(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return the exact max over u of |q'|, |q''|, |q'''| per joint (n,) each."""
        d1 = self.spline.derivative(1)
        q2 = np.max(np.abs(self.spline(self.knots, 2)), axis=0)   # q'' piecewise linear
        q3 = np.max(np.abs(self.spline.c[0]), axis=0) * 6.0       # q''' = 6 c0 per piece
        return abs_max(d1, self.knots), q2, q3

    @cached_property
    def bend_roots(self) -> np.ndarray:
        """Every root of every q''_j (where |q'_j| can peak inside a piece), sorted."""
        from scipy.interpolate import PPoly
        d2 = self.spline.derivative(2)
        return np.unique(np.concatenate([real_roots(PPoly(d2.c[:, :, j], self.knots))
                                         for j in range(self.waypoints.shape[1])] + [[]]))

    def maxima_on(self, u0: float, u1: float) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the exact max over [u0, u1] of |q'| and |q''| per joint (n,).

        q'' is piecewise linear (peaks at the ends or knots), |q'| peaks there or at a root
        of q''.
        """
        def inner(x: np.ndarray) -> np.ndarray:
            return x[(x > u0) & (x < u1)]

        u_k = np.concatenate([[u0, u1], inner(self.knots)])
        u_r = np.concatenate([u_k, inner(self.bend_roots)])
        return np.max(np.abs(self(u_r, 1)), axis=0), np.max(np.abs(self(u_k, 2)), axis=0)

    def extent(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """
        Return (min, max) per joint (n,) over u in [0, 1] and the parameters where they occur.

        From the knots and the roots of q' on every piece.
        """
        from scipy.interpolate import PPoly
        d1 = self.spline.derivative(1)
        lo, hi = np.empty(self.waypoints.shape[1]), np.empty(self.waypoints.shape[1])
        ulo, uhi = np.empty_like(lo), np.empty_like(hi)
        for j in range(self.waypoints.shape[1]):
            u = np.unique(np.concatenate([self.knots,
                                          real_roots(PPoly(d1.c[:, :, j], self.knots))]))
            q = self(u)[:, j]
            lo[j], hi[j], ulo[j], uhi[j] = q.min(), q.max(), u[np.argmin(q)], u[np.argmax(q)]
        return lo, hi, ulo, uhi
