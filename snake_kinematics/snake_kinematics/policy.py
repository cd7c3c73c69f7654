"""
The default IK policy: the admissible family member and h closest to a seed.

Members (branch x elbows x insertion) are visited in the order of a lower bound on their
weighted distance to the seed (plane angle, insertion and elbow flips) and skipped once the
bound reaches the best admissible cost found. Pass 1 minimises each visited member over its
whole geometric h-range by `newton` from the seed's own mid-point height (so consecutive
targets of a path stay on the same branch and elbows); pass 2 searches the analytic
admissible intervals of those whose optimum left the limits, but only where that
out-of-limit optimum is below the best admissible cost. The insertion is the held value, or
(free) the seed's insertion clipped to its range; only if no member is admissible there
are the other insertions of the grid searched.

Scalar kernels on the chain vector cv (construction.py), plain Python or compiled by numba
(compiled.py) from this one source. Units: m and rad; weights w as in `default_weights`.
"""
from __future__ import annotations

import math

from numba.extending import register_jitable
import numpy as np

from .construction import (A2, chord, D_HI, D_LO, ELBOWS, h_max, in_bend_limits, L, OFF, phi_of,
                           REACH, snap, STRAIGHT, TWO_PI, Z0)
from .intervals import member_intervals
from .newton import newton


@register_jitable
def seed_info(cv, sq):
    """
    Return the plane and bend DH angles and P_R4 of a seed.

    (phi, theta_1..theta_4, P_R4 x, y, z) of a seed configuration sq (6,): its plane and
    bend DH angles (rad) and the 3-D position of its mid-point P_R4 (m, base_link).
    """
    phi = sq[1] + cv[OFF]
    t1, t2 = sq[2] + cv[OFF + 1], sq[3] + cv[OFF + 2]
    t3, t4 = sq[4] + cv[OFF + 3], sq[5] + cv[OFF + 4]
    psi2 = t1 + t2
    r = cv[A2] + cv[L] * (math.cos(t1) + math.cos(psi2))
    zz = cv[Z0] + sq[0] + cv[L] * (math.sin(t1) + math.sin(psi2))
    return phi, t1, t2, t3, t4, r * math.cos(phi), r * math.sin(phi), zz


@register_jitable
def seed_h(cv, p4x, p4y, p4z, phi, D, cr, cz, d):
    """Return the seed's mid-point P_R4 expressed as a height (m) over a member's chord."""
    if D <= 0.0:
        return 0.0
    r4 = p4x * math.cos(phi) + p4y * math.sin(phi)
    mr = cv[A2] + 0.5 * cr
    mz = cv[Z0] + d + 0.5 * cz
    return ((r4 - mr) * (-cz) + (p4z - mz) * cr) / D


@register_jitable
def elbow_sign(t):
    """Elbow sign of a half from its middle bend t (rad): t = -2 e beta; 0 if straight."""
    return -1 if t > STRAIGHT else (1 if t < -STRAIGHT else 0)


# Columns of the candidate table (one row per member: branch x insertion x elbows).
C_LB, C_BRANCH, C_PHI, C_E1, C_E2, C_D, C_BASE, C_DI, C_CU, C_HU, C_PENDING = range(11)
C_COLS = 11
# Columns of the chord table (one row per branch x insertion).
K_D, K_GAMMA, K_H0, K_HMAX, K_BMAX, K_DONE = range(6)
K_COLS = 6


@register_jitable
def candidates(cv, x, y, sq, w, st, phi_s, ds, nd, e1s, e2s, cand, order):
    """
    Fill the candidate table with every member and sort it by its bound.

    Fill cand (rows: C_* columns) with every member at the insertions ds[:nd] and order
    with their row indices stably sorted by the lower bound; returns the member count.

    The bound is the plane-angle and insertion distance (the member's base cost) plus, for
    an elbow whose sign differs from the seed's (e1s, e2s; 0 where the seed is straight),
    the seed's own bend (a flipped bend has the other sign).
    """
    f1 = w[3] * st[1] * st[1]
    f2 = w[5] * st[3] * st[3]
    n = 0
    for branch in (1, -1):
        ok, phi = phi_of(cv, x, y, branch, phi_s)
        if not ok:
            continue
        for di in range(nd):
            d = ds[di]
            dp, dd = phi - phi_s, d - sq[0]
            base = w[1] * dp * dp + w[0] * dd * dd
            for e1, e2 in ELBOWS:
                lb = base
                if e1s != 0 and e1 != e1s:
                    lb += f1
                if e2s != 0 and e2 != e2s:
                    lb += f2
                cand[n, C_LB], cand[n, C_BRANCH], cand[n, C_PHI] = lb, branch, phi
                cand[n, C_E1], cand[n, C_E2], cand[n, C_D] = e1, e2, d
                cand[n, C_BASE], cand[n, C_DI], cand[n, C_PENDING] = base, di, 0.0
                n += 1
    for i in range(n):
        order[i] = i
    for i in range(1, n):   # stable insertion sort by the bound
        item = order[i]
        lb = cand[item, C_LB]
        j = i - 1
        while j >= 0 and cand[order[j], C_LB] > lb:
            order[j + 1] = order[j]
            j -= 1
        order[j + 1] = item
    return n


#: Relative slack of `bend_bound` (rounding never prunes a member that could win).
BOUND_SLACK = 1e-9


@register_jitable
def beta_max(cv, D):
    """Return the largest half-angle beta (rad) of a chord D (m), acos(D / 4L), plus slack."""
    c = D / (4.0 * cv[L])
    c = 1.0 if c > 1.0 else (-1.0 if c < -1.0 else c)
    return math.acos(c) + 1e-9


@register_jitable
def bend_bound(w, st, gamma, e1, e2, bmax):
    """
    Return a lower bound (>= 0) on sum_k w_{k+2} (theta_k(h) - st_k)^2 over every h of a member.

    On a member theta_2 = -2 e1 beta, theta_4 = -2 e2 beta and theta_1 + theta_3 / 2 =
    gamma + (3 e1 + e2) beta / 2 (mod 2 pi) depend on beta in [0, bmax] alone; by
    Cauchy-Schwarz w2 r1^2 + w4 r3^2 >= W (r1 + r3 / 2)^2 with W = 4 w2 w4 / (w2 + 4 w4).
    The bound is the least of that 1-D quadratic over beta and the nearest five turns,
    shrunk by BOUND_SLACK. Used only to skip members (never to order them), so the policy's
    answer is the same with it as without it.
    """
    w2, w3, w4, w5 = w[2], w[3], w[4], w[5]
    den = w2 + 4.0 * w4
    W = 4.0 * w2 * w4 / den if den > 0.0 else 0.0
    c = 0.5 * (3 * e1 + e2)
    a2, a4 = 2.0 * e1, 2.0 * e2
    kap = gamma - st[0] - 0.5 * st[2]
    m0 = math.floor(-kap / TWO_PI + 0.5)
    quad = 4.0 * (w3 + w5) + W * c * c
    best = math.inf
    for dm in (-2.0, -1.0, 0.0, 1.0, 2.0):
        k = kap + (m0 + dm) * TWO_PI
        lin = a2 * w3 * st[1] + a4 * w5 * st[3] + W * c * k
        b = -lin / quad if quad > 0.0 else 0.0
        b = 0.0 if b < 0.0 else (bmax if b > bmax else b)
        r2, r4, r13 = a2 * b + st[1], a4 * b + st[3], k + c * b
        v = w3 * r2 * r2 + w5 * r4 * r4 + W * r13 * r13
        if v < best:
            best = v
    return best * (1.0 - BOUND_SLACK)


@register_jitable
def member_slow(cv, D, gamma, e1, e2, hu, w, st, base):
    """
    Search one member's analytic admissible h-intervals.

    (found, cost, h, theta_1..theta_4): the best inside the analytic admissible
    h-intervals of one member (Newton from hu, the member's out-of-limit optimum, clipped
    into each interval).
    """
    L2 = 2.0 * cv[L]
    hmax = h_max(cv, D)
    found = False
    bc, bh, b1, b2, b3, b4 = math.inf, 0.0, 0.0, 0.0, 0.0, 0.0
    for lo, hi in member_intervals(cv, D, gamma, e1, e2):
        c, h, t1, t2, t3, t4 = newton(L2, D, gamma, e1, e2, hu, lo, hi, w, st, base, hmax)
        ok, t1, t2, t3, t4 = snap(cv, t1, t2, t3, t4)
        if not ok:
            continue
        if not found or c < bc:
            found = True
            bc, bh, b1, b2, b3, b4 = c, h, t1, t2, t3, t4
    return found, bc, bh, b1, b2, b3, b4


@register_jitable
def workspace(n_grid):
    """
    Return the working tables (cand, order, chords, ds) of `best_member_in` for a grid.

    For an insertion grid of n_grid values: the candidate table (8 (n_grid + 1), C_COLS),
    its visit order (8 (n_grid + 1),) int64, the chord table (2 (n_grid + 1), K_COLS) and
    the insertions (n_grid + 1,) (m). Their contents on entry do not matter.
    """
    ng = n_grid + 1
    return (np.empty((8 * ng, C_COLS)), np.empty(8 * ng, np.int64), np.empty((2 * ng, K_COLS)),
            np.empty(ng))


@register_jitable
def best_member(cv, x, y, z, sq, w, has_held, held, grid):
    """
    Return the closest admissible member to the seed, or found False.

    (found, cost, branch, e1, e2, d, h, phi, theta_1..theta_4) of the closest admissible
    member to the seed sq (6,) for the target (x, y, z) (m, base_link), or found False.

    has_held, held: the insertion held at `held` (m), or free (the seed's, clipped; then the
    other values of `grid` if nothing is admissible there). w: six joint weights. The
    members' and chords' working tables are made for this call (`workspace`); a loop over
    many targets makes them once and calls `best_member_in`.
    """
    cand, order, chords, ds = workspace(len(grid))
    return best_member_in(cv, x, y, z, sq, w, has_held, held, grid, cand, order, chords, ds)


@register_jitable
def best_member_in(cv, x, y, z, sq, w, has_held, held, grid, cand, order, chords, ds):
    """`best_member` with its working tables given (as made by `workspace(len(grid))`)."""
    phi_s, s1, s2, s3, s4, p4x, p4y, p4z = seed_info(cv, sq)
    st = (s1, s2, s3, s4)
    e1s, e2s = elbow_sign(s2), elbow_sign(s4)
    d0 = held if has_held else min(max(sq[0], cv[D_LO]), cv[D_HI])
    L2 = 2.0 * cv[L]
    reach = cv[REACH] * (1 + 1e-15)
    for stage in range(2):
        if stage == 0:
            ds[0] = d0
            nd = 1
        else:   # nothing admissible at the seed's insertion: the rest of the grid (free insertion)
            if has_held:
                break
            nd = 0
            for v in grid:
                if v != d0:
                    ds[nd] = v
                    nd += 1
            if nd == 0:
                break
        found = False
        bc, bbranch, be1, be2, bd, bh, bphi = math.inf, 1, 1, 1, 0.0, 0.0, 0.0
        b1, b2, b3, b4 = 0.0, 0.0, 0.0, 0.0
        for k in range(2 * nd):
            chords[k, K_DONE] = 0.0
        n = candidates(cv, x, y, sq, w, st, phi_s, ds, nd, e1s, e2s, cand, order)
        n_pending = 0
        for oi in range(n):
            r = order[oi]
            lb = cand[r, C_LB]
            if found and lb >= bc:
                break
            branch = 1 if cand[r, C_BRANCH] > 0.0 else -1
            e1, e2 = int(cand[r, C_E1]), int(cand[r, C_E2])
            d, base, di = cand[r, C_D], cand[r, C_BASE], int(cand[r, C_DI])
            key = (0 if branch > 0 else nd) + di
            if chords[key, K_DONE] == 0.0:
                D, gamma, cr, cz = chord(cv, x, y, z, branch, d)
                chords[key, K_D], chords[key, K_GAMMA] = D, gamma
                chords[key, K_H0] = seed_h(cv, p4x, p4y, p4z, cand[r, C_PHI], D, cr, cz, d)
                chords[key, K_HMAX], chords[key, K_BMAX] = h_max(cv, D), beta_max(cv, D)
                chords[key, K_DONE] = 1.0
            D, gamma = chords[key, K_D], chords[key, K_GAMMA]
            h0, hmax, bmax = chords[key, K_H0], chords[key, K_HMAX], chords[key, K_BMAX]
            if D > reach:
                continue
            if found and base + bend_bound(w, st, gamma, e1, e2, bmax) >= bc:
                continue   # cannot beat the best (pending needs no entry: its cost >= bc)
            # the member over its whole geometric range |h| <= h_max, limits ignored
            c, h, t1, t2, t3, t4 = newton(L2, D, gamma, e1, e2, h0, -hmax, hmax, w, st, base,
                                          hmax)
            if in_bend_limits(cv, t1, t2, t3, t4):
                if not found or c < bc:
                    found = True
                    bc, bbranch, be1, be2, bd, bh, bphi = c, branch, e1, e2, d, h, cand[r, C_PHI]
                    b1, b2, b3, b4 = t1, t2, t3, t4
            else:
                cand[r, C_CU], cand[r, C_HU], cand[r, C_PENDING] = c, h, 1.0
                order[n_pending] = r   # visited slots are free: the pending list in visit order
                n_pending += 1
        for pi in range(n_pending):
            r = order[pi]
            lb, cu = cand[r, C_LB], cand[r, C_CU]
            if found and (lb >= bc or cu >= bc):
                continue
            branch = 1 if cand[r, C_BRANCH] > 0.0 else -1
            e1, e2 = int(cand[r, C_E1]), int(cand[r, C_E2])
            key = (0 if branch > 0 else nd) + int(cand[r, C_DI])
            ok, c, h, t1, t2, t3, t4 = member_slow(cv, chords[key, K_D], chords[key, K_GAMMA],
                                                   e1, e2, cand[r, C_HU], w, st,
                                                   cand[r, C_BASE])
            if ok and (not found or c < bc):
                found = True
                bc, bbranch, be1, be2, bd, bh = c, branch, e1, e2, cand[r, C_D], h
                bphi = cand[r, C_PHI]
                b1, b2, b3, b4 = t1, t2, t3, t4
        if found:
            if abs(b2) <= STRAIGHT:
                # straight halves (beta = 0) are the same pose for every elbow sign: report the
                # seed's labels (+1 where the seed is straight too), so labels never flicker
                be1 = e1s if e1s != 0 else 1
                be2 = e2s if e2s != 0 else 1
            return True, bc, bbranch, be1, be2, bd, bh, bphi, b1, b2, b3, b4
    return False, math.inf, 1, 1, 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
