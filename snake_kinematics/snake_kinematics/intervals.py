"""
The admissible h-set of one family member, from closed-form limit crossings.

Each limit crossing theta_k(h) = bound is a closed-form root: theta_2 and theta_4 depend
on beta alone; the theta_1 and theta_3 equations reduce to cos(2*alpha - c) = D/(2L) -
cos(c). The sub-intervals between consecutive roots are classified at their mid-points, so
the admissible h-set is a union of closed intervals. Scalar kernels on the chain vector cv
(see construction.py), plain Python and numba-compilable alike. No rclpy.
"""
from __future__ import annotations

import math

from numba.extending import register_jitable

from .construction import (angles, BEND_HI, BEND_LO, chord, ELBOWS, h_max, in_bend_limits, L,
                           phi_of, REACH, TWO_PI)


@register_jitable
def alpha_roots(D, ll, c, out, hmax):
    """
    Append the h (m) of the alpha limit crossings to out.

    Append to out the h (m) where cos(alpha) cos(alpha - c) = D / (4L),
    alpha = atan2(h, D/2) in (-pi/2, pi/2).
    """
    k = D / (2.0 * ll) - math.cos(c)
    if k < -1.0 - 1e-12 or k > 1.0 + 1e-12:
        return
    a = math.acos(min(1.0, max(-1.0, k)))
    for base in (c + a, c - a):
        for m in (-2, -1, 0, 1, 2):
            two_al = base + m * TWO_PI
            if -math.pi < two_al < math.pi:
                h = 0.5 * D * math.tan(0.5 * two_al)
                if -hmax <= h <= hmax:
                    out.append(h)


@register_jitable
def beta_roots(D, ll, beta, out, hmax):
    """Append to out the h (m, both signs) where the half-angle beta takes a given value."""
    if not (0.0 <= beta <= 0.5 * math.pi):
        return
    s = 2.0 * ll * math.cos(beta)
    v = s * s - 0.25 * D * D
    if v >= 0.0:
        h = math.sqrt(v)
        if h <= hmax:
            out.append(h)
            out.append(-h)


@register_jitable
def member_intervals(cv, D, gamma, e1, e2):
    """
    Return the closed h-intervals (m) of a member inside the bend limits.

    Closed h-intervals (a list of (lo, hi), m) on which all four bends are inside their
    limits, for a member with chord D (m), direction gamma (rad) and elbows e1, e2.
    """
    ll = cv[L]
    intervals = [(0.0, 0.0)]
    intervals.pop()   # a typed empty list (numba infers the element type from the literal)
    if D > 4.0 * ll * (1 + 1e-15):
        return intervals
    hmax = h_max(cv, D)
    pts = [-hmax, hmax, 0.0]
    degenerate = D < 1e-9
    for b in (cv[BEND_LO + 1], cv[BEND_HI + 1]):              # theta_2 = -2 e1 beta
        beta_roots(D, ll, -e1 * b / 2.0, pts, hmax)
    for b in (cv[BEND_LO + 3], cv[BEND_HI + 3]):              # theta_4 = -2 e2 beta
        beta_roots(D, ll, -e2 * b / 2.0, pts, hmax)
    if degenerate:
        # alpha = +-pi/2 on either side of h = 0: theta_1, theta_3 are functions of beta alone
        for sgn in (1.0, -1.0):
            al = sgn * math.pi / 2
            for b in (cv[BEND_LO], cv[BEND_HI]):
                for m in (-1, 0, 1):
                    beta_roots(D, ll, e1 * (b - gamma - al + m * TWO_PI), pts, hmax)
            if e1 + e2 != 0:
                for b in (cv[BEND_LO + 2], cv[BEND_HI + 2]):
                    beta_roots(D, ll, (b + 2 * al) / (e1 + e2), pts, hmax)
    else:
        for b in (cv[BEND_LO + 2], cv[BEND_HI + 2]):          # theta_3
            if e1 != e2:
                al = -b / 2.0
                if abs(al) < math.pi / 2:
                    h = 0.5 * D * math.tan(al)
                    if -hmax <= h <= hmax:
                        pts.append(h)
            else:                                             # e*beta - alpha = b/2
                alpha_roots(D, ll, -b / 2.0, pts, hmax)
        for b in (cv[BEND_LO], cv[BEND_HI]):                  # theta_1 = gamma + alpha + e1 beta
            alpha_roots(D, ll, b - gamma, pts, hmax)
    pts.sort()
    u = [pts[0]]   # distinct values (exact equality, as a set)
    for v in pts:
        if v != u[-1]:
            u.append(v)
    n = len(u)
    if n == 1:
        ok, t1, t2, t3, t4 = angles(cv, D, gamma, e1, e2, u[0])
        if ok and in_bend_limits(cv, t1, t2, t3, t4):
            intervals.append((u[0], u[0]))
        return intervals
    for i in range(n - 1):
        a, b = u[i], u[i + 1]
        if b - a < 1e-15:
            continue
        ok, t1, t2, t3, t4 = angles(cv, D, gamma, e1, e2, 0.5 * (a + b))
        if ok and in_bend_limits(cv, t1, t2, t3, t4):
            if len(intervals) > 0 and abs(intervals[-1][1] - a) <= 1e-15:
                intervals[-1] = (intervals[-1][0], b)
            else:
                intervals.append((a, b))
    return intervals


@register_jitable
def family_rows(cv, x, y, z, ds):
    """
    Return the admissible members of a target at the insertions ds (m).

    The admissible members of a target (x, y, z) (m) at the insertions ds (m):
    (rows, intervals) with rows [(d, branch, phi, D, gamma, h_max, e1, e2, first, count)],
    `first`/`count` indexing this member's h-intervals in the list `intervals` [(lo, hi)].
    Members without any admissible h are left out.
    """
    rows = [(0.0, 1, 0.0, 0.0, 0.0, 0.0, 1, 1, 0, 0)]
    rows.pop()
    ivs = [(0.0, 0.0)]
    ivs.pop()
    for d in ds:
        for branch in (1, -1):
            ok, phi = phi_of(cv, x, y, branch, 0.0)
            if not ok:
                continue
            D, gamma, cr, cz = chord(cv, x, y, z, branch, d)
            if D > cv[REACH] * (1 + 1e-15):
                continue
            hmax = h_max(cv, D)
            for e1, e2 in ELBOWS:
                iv = member_intervals(cv, D, gamma, e1, e2)
                if len(iv) > 0:
                    rows.append((d, branch, phi, D, gamma, hmax, e1, e2, len(ivs), len(iv)))
                    for pair in iv:
                        ivs.append(pair)
    return rows, ivs
