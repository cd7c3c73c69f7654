"""
Safeguarded Newton over one family member's height h: the hot loop of the IK policy.

Minimises base + sum_k w_{k+2} (theta_k(h) - st_k)^2 over h in [lo, hi]. The search runs
in u with h = h_max sin(u): there sin(beta) = h_max cos(u) / (2L), so the angles are smooth
in u up to the straight-half ends h = +-h_max (in h, d beta/dh is infinite there). Newton
where the Hessian is positive, Gauss-Newton otherwise; steps capped at half the interval and
clipped into it; a fixed iteration budget. One scalar kernel, run as plain Python (the
reference) or compiled by numba (compiled.py); the numpy batch reference (batch.py) is the
same iteration written over arrays and is tested equal. No rclpy.
"""
from __future__ import annotations

import math

from numba.extending import register_jitable

from .construction import TWO_PI, wrap

#: Newton iterations per member (a fixed budget, the same in every path).
NEWTON_ITERS = 6
#: rad of u: a Newton step shorter than this ends the iteration.
STEP_TOL = 1e-12
#: Relative: a later iterate replaces the best only if clearly lower (not by rounding).
COST_TOL = 1e-13


#: asin(1) (rad) as libm computes it: asin(+-1) = +-ASIN_ONE (asin is odd), no call needed.
ASIN_ONE = math.asin(1.0)


@register_jitable
def asin_clipped(v):
    """Return asin(v) (rad) of v clipped to [-1, 1]; the ends (every whole-range search) free."""
    if v >= 1.0:
        return ASIN_ONE
    if v <= -1.0:
        return -ASIN_ONE
    return math.asin(v)


@register_jitable
def newton(L2, D, gam, e1, e2, h, lo, hi, w, st, base, hmax):
    """
    Return (cost, h, theta_1..theta_4) of the best iterate over [lo, hi].

    (cost, h, theta_1, .., theta_4) of the best iterate over h in [lo, hi] (m) from h.

    L2 = 2 L (m); D, gam: the member's chord (m, rad); e1, e2: elbows; w: the six joint
    weights; st: the seed's four bend DH angles (rad); base: the plane-angle and insertion
    part of the cost; hmax: the member's geometric |h| bound (m).
    """
    w2, w3, w4, w5 = w[2], w[3], w[4], w[5]
    s1, s2, s3, s4 = st[0], st[1], st[2], st[3]
    hd = 0.5 * D
    es = e1 + e2
    if hmax <= 0.0:
        al = math.atan2(0.0, hd)
        t1 = wrap(gam + al + e1 * 0.0)
        t2 = -2.0 * e1 * 0.0
        t3 = -2.0 * al + es * 0.0
        t4 = -2.0 * e2 * 0.0
        r1, r2, r3, r4 = t1 - s1, t2 - s2, t3 - s3, t4 - s4
        return (base + w2 * r1 * r1 + w3 * r2 * r2 + w4 * r3 * r3 + w5 * r4 * r4, 0.0,
                t1, t2, t3, t4)
    ulo = asin_clipped(lo / hmax)
    uhi = asin_clipped(hi / hmax)
    u = asin_clipped(h / hmax)
    u = ulo if u < ulo else (uhi if u > uhi else u)
    cap = 0.5 * (uhi - ulo)
    k = hmax / L2
    hd2 = hd * hd
    hdm = hd * hmax
    e1x2, e2x2 = -2.0 * e1, -2.0 * e2
    best_c = math.inf
    best_h, b1, b2, b3, b4 = 0.0, 0.0, 0.0, 0.0, 0.0
    it = 0
    while True:
        su, cu = math.sin(u), math.cos(u)
        hh = hmax * su
        sb = k * cu
        if sb > 1.0:
            sb = 1.0
        beta = math.asin(sb)
        cb = math.cos(beta)
        q2 = hd2 + hh * hh
        al = math.atan2(hh, hd)
        t1 = gam + al + e1 * beta
        if t1 > math.pi:
            t1 -= TWO_PI
        elif t1 <= -math.pi:
            t1 += TWO_PI
        t2 = e1x2 * beta
        t3 = -2.0 * al + es * beta
        t4 = e2x2 * beta
        r1, r2, r3, r4 = t1 - s1, t2 - s2, t3 - s3, t4 - s4
        cost = base + w2 * r1 * r1 + w3 * r2 * r2 + w4 * r3 * r3 + w5 * r4 * r4
        if it == 0 or cost < best_c - COST_TOL * (1.0 + best_c):
            best_c, best_h, b1, b2, b3, b4 = cost, hh, t1, t2, t3, t4
        if it == NEWTON_ITERS or q2 <= 0.0 or cb < 1e-12:
            break
        it += 1
        # d/du of alpha and beta, first and second order
        N = hdm * cu
        a1 = N / q2
        a2 = (-hdm * su * q2 - N * 2.0 * hmax * hmax * su * cu) / (q2 * q2)
        d1 = -k * su / cb
        d2 = -k * (cu / cb + su * (sb / (cb * cb)) * d1)
        j1, j2, j3, j4 = a1 + e1 * d1, e1x2 * d1, -2.0 * a1 + es * d1, e2x2 * d1
        wr1, wr2, wr3, wr4 = w2 * r1, w3 * r2, w4 * r3, w5 * r4
        g = wr1 * j1 + wr2 * j2 + wr3 * j3 + wr4 * j4
        Hg = w2 * j1 * j1 + w3 * j2 * j2 + w4 * j3 * j3 + w5 * j4 * j4
        H = (Hg + wr1 * (a2 + e1 * d2) + wr2 * (e1x2 * d2) + wr3 * (-2.0 * a2 + es * d2)
             + wr4 * (e2x2 * d2))
        if H > 0.0:
            step = -g / H
        elif Hg > 0.0:
            step = -g / Hg
        else:
            break
        if step > cap:
            step = cap
        elif step < -cap:
            step = -cap
        un = u + step
        un = ulo if un < ulo else (uhi if un > uhi else un)
        if abs(un - u) < STEP_TOL:
            break
        u = un
    return best_c, best_h, b1, b2, b3, b4
