"""The default IK policy: the admissible family member and h closest to a seed.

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

from .construction import (A2, D_HI, D_LO, L, OFF, REACH, STRAIGHT, Z0, ELBOWS, chord, h_max,
                           in_bend_limits, phi_of, snap)
from .intervals import member_intervals
from .newton import newton


@register_jitable
def seed_info(cv, sq):
    """(phi, theta_1..theta_4, P_R4 x, y, z) of a seed configuration sq (6,): its plane and
    bend DH angles (rad) and the 3-D position of its mid-point P_R4 (m, base_link)."""
    phi = sq[1] + cv[OFF]
    t1, t2 = sq[2] + cv[OFF + 1], sq[3] + cv[OFF + 2]
    t3, t4 = sq[4] + cv[OFF + 3], sq[5] + cv[OFF + 4]
    psi2 = t1 + t2
    r = cv[A2] + cv[L] * (math.cos(t1) + math.cos(psi2))
    zz = cv[Z0] + sq[0] + cv[L] * (math.sin(t1) + math.sin(psi2))
    return phi, t1, t2, t3, t4, r * math.cos(phi), r * math.sin(phi), zz


@register_jitable
def seed_h(cv, p4x, p4y, p4z, phi, D, cr, cz, d):
    """The seed's mid-point P_R4 expressed as a height (m) over a member's chord."""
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


@register_jitable
def candidates(cv, x, y, sq, w, st, phi_s, ds, e1s, e2s):
    """[(lower bound, branch, phi, e1, e2, d, base cost, insertion index)] for every member
    at the insertions ds, stably sorted by the lower bound: plane-angle and insertion
    distance plus, for an elbow whose sign differs from the seed's (e1s, e2s; 0 where the
    seed is straight), the seed's own bend (a flipped bend has the other sign)."""
    f1 = w[3] * st[1] * st[1]
    f2 = w[5] * st[3] * st[3]
    out = [(0.0, 1, 0.0, 1, 1, 0.0, 0.0, 0)]
    out.pop()
    for branch in (1, -1):
        ok, phi = phi_of(cv, x, y, branch, phi_s)
        if not ok:
            continue
        for di in range(len(ds)):
            d = ds[di]
            dp, dd = phi - phi_s, d - sq[0]
            base = w[1] * dp * dp + w[0] * dd * dd
            for e1, e2 in ELBOWS:
                lb = base
                if e1s != 0 and e1 != e1s:
                    lb += f1
                if e2s != 0 and e2 != e2s:
                    lb += f2
                out.append((lb, branch, phi, e1, e2, d, base, di))
    for i in range(1, len(out)):   # stable insertion sort by the bound
        item = out[i]
        j = i - 1
        while j >= 0 and out[j][0] > item[0]:
            out[j + 1] = out[j]
            j -= 1
        out[j + 1] = item
    return out


@register_jitable
def member_slow(cv, D, gamma, e1, e2, hu, w, st, base):
    """(found, cost, h, theta_1..theta_4): the best inside the analytic admissible
    h-intervals of one member (Newton from hu, the member's out-of-limit optimum, clipped
    into each interval)."""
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
def best_member(cv, x, y, z, sq, w, has_held, held, grid):
    """(found, cost, branch, e1, e2, d, h, phi, theta_1..theta_4) of the closest admissible
    member to the seed sq (6,) for the target (x, y, z) (m, base_link), or found False.

    has_held, held: the insertion held at `held` (m), or free (the seed's, clipped; then the
    other values of `grid` if nothing is admissible there). w: six joint weights."""
    phi_s, s1, s2, s3, s4, p4x, p4y, p4z = seed_info(cv, sq)
    st = (s1, s2, s3, s4)
    e1s, e2s = elbow_sign(s2), elbow_sign(s4)
    d0 = held if has_held else min(max(sq[0], cv[D_LO]), cv[D_HI])
    L2 = 2.0 * cv[L]
    reach = cv[REACH] * (1 + 1e-15)
    for stage in range(2):
        if stage == 0:
            ds = [d0]
        else:   # nothing admissible at the seed's insertion: the rest of the grid (free insertion)
            if has_held:
                break
            ds = [v for v in grid if v != d0]
            if len(ds) == 0:
                break
        found = False
        bc, bbranch, be1, be2, bd, bh, bphi = math.inf, 1, 1, 1, 0.0, 0.0, 0.0
        b1, b2, b3, b4 = 0.0, 0.0, 0.0, 0.0
        pending = [(0.0, 0.0, 0.0, 1, 0.0, 1, 1, 0.0, 0.0, 0.0, 0.0)]
        pending.pop()
        nd = len(ds)
        # chords per (branch, insertion): D, gamma, the seed's height, h_max; done flag
        chords = [(0.0, 0.0, 0.0, 0.0)] * (2 * nd)
        done = [False] * (2 * nd)
        for lb, branch, phi, e1, e2, d, base, di in candidates(cv, x, y, sq, w, st, phi_s, ds,
                                                               e1s, e2s):
            if found and lb >= bc:
                break
            key = (0 if branch > 0 else nd) + di
            if not done[key]:
                D, gamma, cr, cz = chord(cv, x, y, z, branch, d)
                h0 = seed_h(cv, p4x, p4y, p4z, phi, D, cr, cz, d)
                chords[key] = (D, gamma, h0, h_max(cv, D))
                done[key] = True
            D, gamma, h0, hmax = chords[key]
            if D > reach:
                continue
            # the member over its whole geometric range |h| <= h_max, limits ignored
            c, h, t1, t2, t3, t4 = newton(L2, D, gamma, e1, e2, h0, -hmax, hmax, w, st, base,
                                          hmax)
            if in_bend_limits(cv, t1, t2, t3, t4):
                if not found or c < bc:
                    found = True
                    bc, bbranch, be1, be2, bd, bh, bphi = c, branch, e1, e2, d, h, phi
                    b1, b2, b3, b4 = t1, t2, t3, t4
            else:
                pending.append((lb, c, h, branch, phi, e1, e2, d, base, D, gamma))
        for lb, cu, hu, branch, phi, e1, e2, d, base, D, gamma in pending:
            if found and (lb >= bc or cu >= bc):
                continue
            ok, c, h, t1, t2, t3, t4 = member_slow(cv, D, gamma, e1, e2, hu, w, st, base)
            if ok and (not found or c < bc):
                found = True
                bc, bbranch, be1, be2, bd, bh, bphi = c, branch, e1, e2, d, h, phi
                b1, b2, b3, b4 = t1, t2, t3, t4
        if found:
            if abs(b2) <= STRAIGHT:
                # straight halves (beta = 0) are the same pose for every elbow sign: report the
                # seed's labels (+1 where the seed is straight too), so labels never flicker
                be1 = e1s if e1s != 0 else 1
                be2 = e2s if e2s != 0 else 1
            return True, bc, bbranch, be1, be2, bd, bh, bphi, b1, b2, b3, b4
    return False, math.inf, 1, 1, 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
