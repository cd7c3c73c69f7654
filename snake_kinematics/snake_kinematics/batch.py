"""Vectorised batch IK (numpy): the same answers as geometric.solve, row by row.

Every row runs the same policy as `solve`: the eight members (branch x elbows) at the seed's
insertion (clipped, or the held one), each minimised by the same safeguarded Newton in
u = asin(h / h_max) from the seed's own mid-point height, the same fixed iteration budget and
stopping rules, then the member of least distance (ties to the first in lower-bound order,
as `solve` visits them). A row is handed to the scalar `solve` whenever the vector path
cannot prove it reproduces it: a member that `solve` would visit left the limits at a
cost below the best admissible one (so `solve` searches its analytic intervals), no member is admissible at that insertion (the
insertion grid or the DLS fallback), the target is on the insertion axis or at a plane-angle
limit, or the input is bad. Those rows are rare for this robot (see bench/ik.py).
"""
from __future__ import annotations

import numpy as np

from . import geometric as g
from .geometric import BatchSolution, UnreachableError, solve

_CHUNK = 8192


def solve_batch(model, targets, seeds=None, weights=None, insertion=None, refine=True) -> BatchSolution:
    try:
        P = np.asarray(targets, dtype=float)
    except (TypeError, ValueError):
        raise UnreachableError('bad_shape', 'targets must be an (N, 3) array of numbers') from None
    if P.ndim != 2 or P.shape[1] != 3:
        raise UnreachableError('bad_shape', f'targets must have shape (N, 3); got {P.shape}')
    n = P.shape[0]
    ch = g.chain_of(model)
    held = g._check_insertion(ch, insertion)
    if seeds is None:
        S = np.broadcast_to(np.array(ch.home), (n, 6))
    else:
        S = np.asarray(seeds, dtype=float)
        if S.shape == (6,):
            S = np.broadcast_to(S, (n, 6))
        if S.shape != (n, 6):
            raise ValueError(f'seeds must be (6,) or ({n}, 6); got {S.shape}')
        if not np.all(np.isfinite(S)):
            raise ValueError('seeds must be finite joint values')
    w = g._default_weights_tuple(model) if weights is None else tuple(float(v) for v in np.asarray(weights, float))
    if len(w) != 6 or not all(np.isfinite(w)) or any(v < 0 for v in w):
        raise ValueError(f'weights must be 6 non-negative numbers; got {weights!r}')

    out_q = np.full((n, 6), np.nan)
    out_branch = np.zeros(n, int)
    out_elbows = np.zeros((n, 2), int)
    out_h = np.full(n, np.nan)
    out_ins = np.full(n, np.nan)
    out_err = np.full(n, np.nan)
    out_method = np.full(n, '', dtype=object)
    ok = np.zeros(n, bool)
    errors: list = [None] * n

    scalar_rows: list[int] = []
    for a in range(0, n, _CHUNK):
        b = min(n, a + _CHUNK)
        done = _vector_rows(ch, P[a:b], S[a:b], w, held)
        fast = done['fast']
        idx = np.arange(a, b)[fast]
        out_q[idx] = done['q'][fast]
        out_branch[idx] = done['branch'][fast]
        out_elbows[idx] = done['elbows'][fast]
        out_h[idx] = done['h'][fast]
        out_ins[idx] = done['d'][fast]
        out_err[idx] = done['err'][fast]
        out_method[idx] = 'geometric'
        ok[idx] = True
        scalar_rows += list(np.arange(a, b)[~fast])
    for i in scalar_rows:
        try:
            s = solve(model, P[i], seed=None if seeds is None else S[i], weights=weights, insertion=insertion,
                      refine=refine)
        except UnreachableError as e:
            errors[i] = e
            continue
        out_q[i], out_branch[i], out_elbows[i], out_h[i], out_ins[i], out_err[i], out_method[i] = (
            s.q, s.branch, s.elbows, s.h, s.insertion, s.error_m, s.method)
        ok[i] = True
    return BatchSolution(out_q, out_branch, out_elbows, out_h, out_ins, out_err, out_method, ok, errors)


def _newton_vec(L2, D, gam, e1, e2, h0, hmax, w, st, base, iters=g.NEWTON_ITERS):
    """geometric._newton for arrays (one row per target), lo = -h_max, hi = h_max."""
    w2, w3, w4, w5 = w[2], w[3], w[4], w[5]
    s1, s2, s3, s4 = st
    hd = 0.5 * D
    es = e1 + e2
    pos = hmax > 0.0
    safe = np.where(pos, hmax, 1.0)
    ulo = np.where(pos, -np.pi / 2, 0.0)
    uhi = np.where(pos, np.pi / 2, 0.0)
    u = np.where(pos, np.arcsin(np.clip(h0 / safe, -1.0, 1.0)), 0.0)
    u = np.clip(u, ulo, uhi)
    cap = 0.5 * (uhi - ulo)
    k = np.where(pos, hmax / L2, 0.0)
    active = pos.copy()
    best_c = np.full(D.shape, np.inf)   # inf - tol * inf is nan: the first iterate is taken below
    best_h = np.zeros(D.shape)
    best_t = np.zeros(D.shape + (4,))
    for it in range(iters + 1):
        su, cu = np.sin(u), np.cos(u)
        hh = np.where(pos, hmax * su, 0.0)
        sb = np.minimum(k * cu, 1.0)
        beta = np.arcsin(sb)
        cb = np.cos(beta)
        q2 = hd * hd + hh * hh
        al = np.arctan2(hh, hd)
        t1 = gam + al + e1 * beta
        t1 = np.where(t1 > np.pi, t1 - 2 * np.pi, np.where(t1 <= -np.pi, t1 + 2 * np.pi, t1))
        t2 = -2.0 * e1 * beta
        t3 = -2.0 * al + es * beta
        t4 = -2.0 * e2 * beta
        r1, r2, r3, r4 = t1 - s1, t2 - s2, t3 - s3, t4 - s4
        cost = base + w2 * r1 * r1 + w3 * r2 * r2 + w4 * r3 * r3 + w5 * r4 * r4
        better = (cost < best_c - g._COST_TOL * (1.0 + best_c)) if it else np.ones(D.shape, bool)
        best_c = np.where(better, cost, best_c)
        best_h = np.where(better, hh, best_h)
        best_t = np.where(better[:, None], np.stack([t1, t2, t3, t4], axis=1), best_t)
        if it == iters:
            break
        active &= (q2 > 0.0) & (cb >= 1e-12)
        if not active.any():
            break
        q2s = np.where(q2 > 0.0, q2, 1.0)
        cbs = np.where(cb > 0.0, cb, 1.0)
        N = hd * hmax * cu
        a1 = N / q2s
        a2 = (-hd * hmax * su * q2s - N * 2.0 * hmax * hmax * su * cu) / (q2s * q2s)
        b1 = -k * su / cbs
        b2 = -k * (cu / cbs + su * (sb / (cbs * cbs)) * b1)
        j1, j2, j3, j4 = a1 + e1 * b1, -2.0 * e1 * b1, -2.0 * a1 + es * b1, -2.0 * e2 * b1
        k1, k2, k3, k4 = a2 + e1 * b2, -2.0 * e1 * b2, -2.0 * a2 + es * b2, -2.0 * e2 * b2
        gr = w2 * r1 * j1 + w3 * r2 * j2 + w4 * r3 * j3 + w5 * r4 * j4
        Hg = w2 * j1 * j1 + w3 * j2 * j2 + w4 * j3 * j3 + w5 * j4 * j4
        H = Hg + w2 * r1 * k1 + w3 * r2 * k2 + w4 * r3 * k3 + w5 * r4 * k4
        use_h = H > 0.0
        use_g = ~use_h & (Hg > 0.0)
        active &= use_h | use_g
        step = np.where(use_h, -gr / np.where(use_h, H, 1.0), -gr / np.where(use_g, Hg, 1.0))
        step = np.clip(step, -cap, cap)
        un = np.clip(u + step, ulo, uhi)
        active &= np.abs(un - u) >= g._STEP_TOL
        u = np.where(active, un, u)
    return best_c, best_h, best_t


def _vector_rows(ch, P, S, w, held):
    """The vector path for a chunk; 'fast' marks the rows it answered exactly as solve."""
    m = P.shape[0]
    x, y, z = P[:, 0], P[:, 1], P[:, 2]
    finite = np.all(np.isfinite(P), axis=1)
    off = np.array(ch.off)
    # seed: plane angle, bend angles, P_R4 (as geometric._seed_info)
    phi_s = S[:, 1] + off[0]
    st = S[:, 2:] + off[1:]
    psi2 = st[:, 0] + st[:, 1]
    r4 = ch.a2 + ch.L * (np.cos(st[:, 0]) + np.cos(psi2))
    z4 = ch.z0 + S[:, 0] + ch.L * (np.sin(st[:, 0]) + np.sin(psi2))
    pR4 = (r4 * np.cos(phi_s), r4 * np.sin(phi_s), z4)
    e1s = np.where(st[:, 1] > g._STRAIGHT, -1, np.where(st[:, 1] < -g._STRAIGHT, 1, 0))
    e2s = np.where(st[:, 3] > g._STRAIGHT, -1, np.where(st[:, 3] < -g._STRAIGHT, 1, 0))
    d0 = np.full(m, held) if held is not None else np.clip(S[:, 0], ch.d_lo, ch.d_hi)
    rho = np.hypot(x, y)
    axis = rho == 0.0
    fast = finite & ~axis
    L2 = 2.0 * ch.L
    st_cols = (st[:, 0], st[:, 1], st[:, 2], st[:, 3])
    f1 = w[3] * st[:, 1] ** 2
    f2 = w[5] * st[:, 3] ** 2
    results = []   # per candidate: (lb, cost, h, t, feasible, reachable, branch, e1, e2, phi)
    for branch in (1, -1):
        phi = np.arctan2(y, x) if branch > 0 else np.arctan2(-y, -x)
        phi_ok = (phi >= ch.phi_lo) & (phi <= ch.phi_hi) & (np.abs(np.abs(phi) - np.pi) >= 1e-15)
        fast &= phi_ok | ~finite
        cr = branch * rho - ch.a2
        cz = z - ch.z0 - d0
        D = np.hypot(cr, cz)
        gam = np.where(D > 0.0, np.arctan2(cz, cr), 0.0)
        reach = D <= ch.reach * (1 + 1e-15)
        hmax = np.sqrt(np.maximum(4.0 * ch.L * ch.L - 0.25 * D * D, 0.0))
        # the seed's P_R4 as a height over this chord (geometric._seed_h)
        rr = pR4[0] * np.cos(phi) + pR4[1] * np.sin(phi)
        mr = ch.a2 + 0.5 * cr
        mz = ch.z0 + d0 + 0.5 * cz
        h0 = np.where(D > 0.0, ((rr - mr) * (-cz) + (pR4[2] - mz) * cr) / np.where(D > 0.0, D, 1.0), 0.0)
        base = w[1] * (phi - phi_s) ** 2 + w[0] * (d0 - S[:, 0]) ** 2
        for e1, e2 in g._ELBOWS:
            lb = base + np.where((e1s != 0) & (e1s != e1), f1, 0.0) + np.where((e2s != 0) & (e2s != e2), f2, 0.0)
            c, h, t = _newton_vec(L2, D, gam, float(e1), float(e2), h0, hmax, w, st_cols, base)
            lo, hi = np.array(ch.bend_lo), np.array(ch.bend_hi)
            feas = np.all((t >= lo) & (t <= hi), axis=1) & reach
            results.append((lb, np.where(feas, c, np.inf), h, t, feas, reach, branch, e1, e2, phi, c))
    K = len(results)
    LB = np.stack([r[0] for r in results], axis=1)
    C = np.stack([r[1] for r in results], axis=1)
    FEAS = np.stack([r[4] for r in results], axis=1)
    REACH = np.stack([r[5] for r in results], axis=1)
    order = np.argsort(LB, axis=1, kind='stable')
    rows = np.arange(m)[:, None]
    C_sorted = C[rows, order]
    pick_sorted = np.argmin(C_sorted, axis=1)
    pick = order[np.arange(m), pick_sorted]
    best = C[np.arange(m), pick]
    any_feas = np.isfinite(best)
    # a member solve would visit (lower bound below the answer) that needs its slow path
    CU = np.stack([r[10] for r in results], axis=1)
    needs_slow = np.any(REACH & ~FEAS & (LB < best[:, None]) & (CU < best[:, None]), axis=1)
    fast &= any_feas & ~needs_slow
    branch = np.array([r[6] for r in results])[pick]
    e1 = np.array([r[7] for r in results])[pick]
    e2 = np.array([r[8] for r in results])[pick]
    H = np.stack([r[2] for r in results], axis=1)[np.arange(m), pick]
    T = np.stack([r[3] for r in results], axis=1)[np.arange(m), pick]
    PHI = np.stack([r[9] for r in results], axis=1)[np.arange(m), pick]
    straight = np.abs(T[:, 1]) <= g._STRAIGHT
    e1 = np.where(straight, np.where(e1s != 0, e1s, 1), e1)
    e2 = np.where(straight, np.where(e2s != 0, e2s, 1), e2)
    q = np.empty((m, 6))
    q[:, 0] = d0
    q[:, 1] = PHI - off[0]
    q[:, 2:] = T - off[1:]
    # position error by the chain's FK (as geometric._tip)
    psi = np.cumsum(T, axis=1)
    r_tip = ch.a2 + ch.L * np.cos(psi).sum(axis=1)
    z_tip = ch.z0 + d0 + ch.L * np.sin(psi).sum(axis=1)
    err = np.sqrt((r_tip * np.cos(PHI) - x) ** 2 + (r_tip * np.sin(PHI) - y) ** 2 + (z_tip - z) ** 2)
    del K
    return {'fast': fast, 'q': q, 'branch': branch, 'elbows': np.stack([e1, e2], axis=1), 'h': H, 'd': d0,
            'err': err}
