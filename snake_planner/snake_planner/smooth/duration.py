"""
The duration search of a smooth motion: the shortest proven T of u = s(t / T) (no rclpy).

Timing: u(t) = s(t / T) with the cycloid s(tau) = tau - sin(2 pi tau) / (2 pi)
(timing.cycloid_law). With s' = 1 - cos(2 pi tau), s'' = 2 pi sin(2 pi tau) (derivatives in
tau),

    qd = q'(u) s' / T,    qdd = (q''(u) s'^2 + q'(u) s'') / T^2,

so velocity scales with 1/T and acceleration with 1/T^2, and both vanish at tau = 0 and 1
(s' = s'' = 0): rest at the ends only. The shortest T meeting every limit is
T = max_j max(F_j / v_j, sqrt(G_j / a_j)) with F_j = max |q'_j s'| and
G_j = max |q''_j s'^2 + q'_j s''| over tau. Both are taken on a uniform tau grid of N + 1
points and padded by the Lipschitz bound: between grid points (spacing 1/N) a function with
|f'| <= L exceeds its grid maximum by at most L / (2 N). Here
|d/dtau (q' s')| <= 4 Q2 + 2 pi Q1 and |d/dtau (q'' s'^2 + q' s'')| <= 8 Q3 + 12 pi Q2
+ 4 pi^2 Q1 with Q1, Q2, Q3 the exact maxima of |q'|, |q''|, |q'''| over u (per joint). So
the padded T provably respects every limit; N is chosen so that the padding costs at most
`tolerance` (relative) of T. Times in s; limits in m/s, rad/s, m/s^2, rad/s^2.
"""
from __future__ import annotations

import math

import numpy as np

from .curve import Curve
from ..timing import cycloid_law, TWO_PI

GRID = 4096     # tau intervals of the first grid (the only one in the knot-spacing search)


def shortest_duration(curve: Curve, velocity_limit: np.ndarray, acceleration_limit: np.ndarray,
                      tolerance: float = 1e-3, max_grid: int = 400_000,
                      refine: bool = True) -> float:
    """
    Return the shortest T (s) of u = s(t / T) along `curve` that provably keeps the limits.

    Every joint stays within its velocity and acceleration limit (grid maximum + Lipschitz
    padding, module doc); the padding is at most `tolerance` of T unless that needs more
    than `max_grid` intervals (refine=False: the GRID-interval bound only, still proven,
    possibly longer).
    """
    Q1, Q2, Q3 = curve.derivative_maxima()
    Lf = 4.0 * Q2 + TWO_PI * Q1
    Lg = 8.0 * Q3 + 6.0 * TWO_PI * Q2 + TWO_PI ** 2 * Q1

    def bound(N: int) -> tuple[float, float]:
        tau = np.linspace(0.0, 1.0, N + 1)
        u, sd, sdd = cycloid_law(tau)
        d1, d2 = curve(u, 1), curve(u, 2)
        F = np.max(np.abs(d1 * sd[:, None]), axis=0)
        G = np.max(np.abs(d2 * (sd * sd)[:, None] + d1 * sdd[:, None]), axis=0)
        T_grid = float(max(np.max(F / velocity_limit),
                           math.sqrt(np.max(G / acceleration_limit))))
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


def best_spacing(W: np.ndarray, velocity_limit: np.ndarray, acceleration_limit: np.ndarray,
                 alpha_max: float = 0.98, iterations: int = 14) -> Curve:
    """
    Return the curve through W (m, n) with the knot spacing of the shortest proven duration.

    The spacing alpha (Curve.through) is searched on the first grid (shortest_duration
    without refinement): golden-section search over [0, alpha_max] (a heuristic: the
    duration need not be unimodal in alpha; every result is timed and verified anyway).
    """
    g = (math.sqrt(5.0) - 1.0) / 2.0
    cost = {}

    def f(alpha: float) -> float:
        if alpha not in cost:
            curve = Curve.through(W, velocity_limit, acceleration_limit, alpha)
            cost[alpha] = shortest_duration(curve, velocity_limit, acceleration_limit,
                                            refine=False)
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
