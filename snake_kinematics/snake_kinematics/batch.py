"""
The numpy batch path: the reference the compiled batch is tested against.

`solve_batch_numpy(solver, ...)` answers every row as `solve` does: its eight members
(branch x elbows) at the seed's insertion (clipped, or the held one) visited in the order of
their lower bounds, a member minimised only while its bound is below the row's best
admissible cost so far (step j runs each row's j-th member, all rows at once), each by the
same safeguarded Newton in u = asin(h / h_max) (`newton_vec`, newton.newton over arrays)
from the seed's own mid-point height with the same fixed iteration budget and stopping
rules. A row is handed to the solver's scalar `solve` whenever the vector path cannot
prove it reproduces it: a visited member left the limits at a cost below the best
admissible one (so `solve` searches its analytic intervals), no member is admissible at
that insertion (the insertion grid or the DLS fallback), the target is on the insertion
axis or at a plane-angle limit, or the input is bad. Those rows are rare for this robot.
No rclpy.
"""
from __future__ import annotations

import numpy as np

from .chain import check_insertion, GeometricChain
from .construction import ELBOWS, STRAIGHT
from .errors import UnreachableError
from .newton import COST_TOL, NEWTON_ITERS, STEP_TOL
from .solution import BatchSolution

__all__ = ['solve_batch_numpy', 'vector_rows', 'newton_vec', 'batch_inputs', 'batch_weights',
           'fill_row']

CHUNK = 8192


def solve_batch_numpy(solver, targets, seeds=None, weights=None, insertion=None,
                      refine=True) -> BatchSolution:
    """IkSolver.solve_batch by numpy over rows (+ solver.solve for the rows it cannot prove)."""
    ch = solver.chain
    P, S, n = batch_inputs(ch, targets, seeds)
    held = check_insertion(ch, insertion)
    w, _ = batch_weights(solver, weights)
    res = BatchSolution(np.full((n, 6), np.nan), np.zeros(n, int), np.zeros((n, 2), int),
                        np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan),
                        np.full(n, '', dtype=object), np.zeros(n, bool), [None] * n)
    scalar_rows: list[int] = []
    for a in range(0, n, CHUNK):
        b = min(n, a + CHUNK)
        done = vector_rows(ch, P[a:b], S[a:b], w, held)
        fast = done['fast']
        idx = np.arange(a, b)[fast]
        res.q[idx] = done['q'][fast]
        res.branch[idx] = done['branch'][fast]
        res.elbows[idx] = done['elbows'][fast]
        res.h[idx] = done['h'][fast]
        res.insertion[idx] = done['d'][fast]
        res.error_m[idx] = done['err'][fast]
        res.method[idx] = 'geometric'
        res.ok[idx] = True
        scalar_rows += np.arange(a, b)[~fast].tolist()
    for i in scalar_rows:
        fill_row(solver, res, i, P[i], None if seeds is None else S[i], weights, insertion, refine)
    return res


def batch_inputs(ch: GeometricChain, targets, seeds):
    """(P (N, 3), S (N, 6), N) checked; UnreachableError('bad_shape') / ValueError."""
    try:
        P = np.asarray(targets, dtype=float)
    except (TypeError, ValueError):
        raise UnreachableError('bad_shape', 'targets must be an (N, 3) array of numbers') from None
    if P.ndim != 2 or P.shape[1] != 3:
        raise UnreachableError('bad_shape', f'targets must have shape (N, 3); got {P.shape}')
    n = P.shape[0]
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
    return P, S, n


def batch_weights(solver, weights):
    """(tuple, array) of batch weights (the defaults if None); ValueError if bad."""
    if weights is None:
        return solver.default_weights, np.array(solver.default_weights)
    w = tuple(float(v) for v in np.asarray(weights, float))
    if len(w) != 6 or not all(np.isfinite(w)) or any(v < 0 for v in w):
        raise ValueError(f'weights must be 6 non-negative numbers; got {weights!r}')
    return w, np.array(w)


def fill_row(solver, res: BatchSolution, i: int, target, seed, weights, insertion,
             refine) -> None:
    """Row i of a batch answered by solver.solve (its fallback or its error)."""
    try:
        s = solver.solve(target, seed=seed, weights=weights, insertion=insertion, refine=refine)
    except UnreachableError as e:
        res.errors[i] = e
        return
    res.q[i], res.branch[i], res.elbows[i], res.h[i], res.insertion[i] = (
        s.q, s.branch, s.elbows, s.h, s.insertion)
    res.error_m[i], res.method[i], res.ok[i] = s.error_m, s.method, True


def newton_vec(L2, D, gam, e1, e2, h0, hmax, w, st, base, iters=NEWTON_ITERS):
    """
    Run newton.newton over arrays, one row per target.

    newton.newton for arrays (one row per target, e1 and e2 per row or scalar),
    lo = -h_max, hi = h_max. Returns (cost, h, (theta_1..theta_4)) of each row's best iterate.
    """
    w2, w3, w4, w5 = w[2], w[3], w[4], w[5]
    s1, s2, s3, s4 = st
    hd = 0.5 * D
    hd2 = hd * hd
    es = e1 + e2
    e1x2, e2x2 = -2.0 * e1, -2.0 * e2
    pos = hmax > 0.0
    safe = np.where(pos, hmax, 1.0)
    ulo = np.where(pos, -np.pi / 2, 0.0)
    uhi = np.where(pos, np.pi / 2, 0.0)
    u = np.where(pos, np.arcsin(np.clip(h0 / safe, -1.0, 1.0)), 0.0)
    u = np.clip(u, ulo, uhi)
    cap = 0.5 * (uhi - ulo)
    k = np.where(pos, hmax / L2, 0.0)
    active = pos.copy()
    for it in range(iters + 1):
        su, cu = np.sin(u), np.cos(u)
        hh = hmax * su
        sb = np.minimum(k * cu, 1.0)
        beta = np.arcsin(sb)
        cb = np.cos(beta)
        q2 = hd2 + hh * hh
        al = np.arctan2(hh, hd)
        t1 = gam + al + e1 * beta
        t1 = np.where(t1 > np.pi, t1 - 2 * np.pi, np.where(t1 <= -np.pi, t1 + 2 * np.pi, t1))
        t2 = e1x2 * beta
        t3 = -2.0 * al + es * beta
        t4 = e2x2 * beta
        r1, r2, r3, r4 = t1 - s1, t2 - s2, t3 - s3, t4 - s4
        wr1, wr2, wr3, wr4 = w2 * r1, w3 * r2, w4 * r3, w5 * r4
        cost = base + wr1 * r1 + wr2 * r2 + wr3 * r3 + wr4 * r4
        if it == 0:
            best_c, best_h, b1_, b2_, b3_, b4_ = cost, hh, t1, t2, t3, t4
        else:
            better = cost < best_c - COST_TOL * (1.0 + best_c)
            best_c = np.where(better, cost, best_c)
            best_h = np.where(better, hh, best_h)
            b1_, b2_ = np.where(better, t1, b1_), np.where(better, t2, b2_)
            b3_, b4_ = np.where(better, t3, b3_), np.where(better, t4, b4_)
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
        j1, j2, j3, j4 = a1 + e1 * b1, e1x2 * b1, -2.0 * a1 + es * b1, e2x2 * b1
        gr = wr1 * j1 + wr2 * j2 + wr3 * j3 + wr4 * j4
        Hg = w2 * j1 * j1 + w3 * j2 * j2 + w4 * j3 * j3 + w5 * j4 * j4
        H = (Hg + wr1 * (a2 + e1 * b2) + wr2 * (e1x2 * b2) + wr3 * (-2.0 * a2 + es * b2)
             + wr4 * (e2x2 * b2))
        use_h = H > 0.0
        use_g = ~use_h & (Hg > 0.0)
        active &= use_h | use_g
        step = -gr / np.where(use_h, H, np.where(use_g, Hg, 1.0))
        step = np.clip(step, -cap, cap)
        un = np.clip(u + step, ulo, uhi)
        active &= np.abs(un - u) >= STEP_TOL
        u = np.where(active, un, u)
    return best_c, best_h, (b1_, b2_, b3_, b4_)


E1 = np.array([e[0] for e in ELBOWS], float)
E2 = np.array([e[1] for e in ELBOWS], float)


def vector_rows(ch, P, S, w, held):
    """
    Run the vector path for a chunk; 'fast' marks the rows it answered exactly as solve.

    The members are visited as `solve` visits them: each row's eight (branch, elbows) in the
    order of their lower bounds, a member computed only for the rows whose bound is still
    below their best admissible cost so far (all rows of step j at once, whatever member is
    j-th for each).
    """
    m = P.shape[0]
    rows = np.arange(m)
    x, y, z = P[:, 0], P[:, 1], P[:, 2]
    finite = np.all(np.isfinite(P), axis=1)
    off = np.array(ch.off)
    # seed: plane angle, bend angles, P_R4 (as policy.seed_info)
    phi_s = S[:, 1] + off[0]
    st = S[:, 2:] + off[1:]
    psi2 = st[:, 0] + st[:, 1]
    r4 = ch.a2 + ch.L * (np.cos(st[:, 0]) + np.cos(psi2))
    z4 = ch.z0 + S[:, 0] + ch.L * (np.sin(st[:, 0]) + np.sin(psi2))
    pR4 = (r4 * np.cos(phi_s), r4 * np.sin(phi_s), z4)
    e1s = np.where(st[:, 1] > STRAIGHT, -1, np.where(st[:, 1] < -STRAIGHT, 1, 0))
    e2s = np.where(st[:, 3] > STRAIGHT, -1, np.where(st[:, 3] < -STRAIGHT, 1, 0))
    d0 = np.full(m, held) if held is not None else np.clip(S[:, 0], ch.d_lo, ch.d_hi)
    rho = np.hypot(x, y)
    axis = rho == 0.0
    fast = finite & ~axis
    L2 = 2.0 * ch.L
    f1 = w[3] * st[:, 1] ** 2
    f2 = w[5] * st[:, 3] ** 2
    # per branch (index 0: +1, 1: -1), shape (2, m)
    PHI, D, GAM, HMAX, H0, BASE = (np.empty((2, m)) for _ in range(6))
    for bi, branch in enumerate((1, -1)):
        phi = np.arctan2(y, x) if branch > 0 else np.arctan2(-y, -x)
        phi_ok = (phi >= ch.phi_lo) & (phi <= ch.phi_hi) & (np.abs(np.abs(phi) - np.pi) >= 1e-15)
        fast &= phi_ok | ~finite
        cr = branch * rho - ch.a2
        cz = z - ch.z0 - d0
        Db = np.hypot(cr, cz)
        PHI[bi], D[bi] = phi, Db
        GAM[bi] = np.where(Db > 0.0, np.arctan2(cz, cr), 0.0)
        HMAX[bi] = np.sqrt(np.maximum(4.0 * ch.L * ch.L - 0.25 * Db * Db, 0.0))
        # the seed's P_R4 as a height over this chord (policy.seed_h)
        rr = pR4[0] * np.cos(phi) + pR4[1] * np.sin(phi)
        mr = ch.a2 + 0.5 * cr
        mz = ch.z0 + d0 + 0.5 * cz
        H0[bi] = np.where(Db > 0.0, ((rr - mr) * (-cz) + (pR4[2] - mz) * cr)
                          / np.where(Db > 0.0, Db, 1.0), 0.0)
        BASE[bi] = w[1] * (phi - phi_s) ** 2 + w[0] * (d0 - S[:, 0]) ** 2
    # the eight members k = 4 * branch index + elbow index, as policy.candidates
    LB = np.empty((m, 8))
    for k in range(8):
        e1, e2 = ELBOWS[k % 4]
        LB[:, k] = BASE[k // 4] + np.where((e1s != 0) & (e1s != e1), f1, 0.0) + np.where(
            (e2s != 0) & (e2s != e2), f2, 0.0)
    order = np.argsort(LB, axis=1, kind='stable')
    reach = ch.reach * (1 + 1e-15)
    lo, hi = np.array(ch.bend_lo), np.array(ch.bend_hi)
    best_c = np.full(m, np.inf)
    best_k = np.zeros(m, int)
    best_h = np.zeros(m)
    best_t = np.zeros((m, 4))
    # visited, reachable, out of the limits: (lb, free optimum cost) kept
    slow = np.zeros((m, 8), bool)
    CU = np.full((m, 8), np.inf)
    for j in range(8):
        kj = order[:, j]
        sel = np.nonzero(LB[rows, kj] < best_c)[0]
        if sel.size == 0:
            break
        kk = kj[sel]
        bi, ei = kk // 4, kk % 4
        Dj = D[bi, sel]
        ok = Dj <= reach
        sel, kk, bi, ei, Dj = sel[ok], kk[ok], bi[ok], ei[ok], Dj[ok]
        if sel.size == 0:
            continue
        c, h, t = newton_vec(L2, Dj, GAM[bi, sel], E1[ei], E2[ei], H0[bi, sel], HMAX[bi, sel], w,
                             (st[sel, 0], st[sel, 1], st[sel, 2], st[sel, 3]), BASE[bi, sel])
        feas = ((t[0] >= lo[0]) & (t[0] <= hi[0]) & (t[1] >= lo[1]) & (t[1] <= hi[1])
                & (t[2] >= lo[2]) & (t[2] <= hi[2]) & (t[3] >= lo[3]) & (t[3] <= hi[3]))
        slow[sel[~feas], kk[~feas]] = True
        CU[sel, kk] = c
        win = feas & (c < best_c[sel])
        r = sel[win]
        best_c[r], best_k[r], best_h[r] = c[win], kk[win], h[win]
        best_t[r] = np.stack([t[0][win], t[1][win], t[2][win], t[3][win]], axis=1)
    any_feas = np.isfinite(best_c)
    # a member solve would search inside its intervals (bound and free optimum below the answer)
    needs_slow = np.any(slow & (LB < best_c[:, None]) & (CU < best_c[:, None]), axis=1)
    fast &= any_feas & ~needs_slow
    bi, ei = best_k // 4, best_k % 4
    branch = np.where(bi == 0, 1, -1)
    e1 = np.where(np.isin(ei, (0, 1)), 1, -1)
    e2 = np.where(np.isin(ei, (0, 2)), 1, -1)
    T = best_t
    PHI_best = PHI[bi, rows]
    straight = np.abs(T[:, 1]) <= STRAIGHT
    e1 = np.where(straight, np.where(e1s != 0, e1s, 1), e1)
    e2 = np.where(straight, np.where(e2s != 0, e2s, 1), e2)
    q = np.empty((m, 6))
    q[:, 0] = d0
    q[:, 1] = PHI_best - off[0]
    q[:, 2:] = T - off[1:]
    # position error by the chain's FK (as construction.tip)
    psi = np.cumsum(T, axis=1)
    r_tip = ch.a2 + ch.L * np.cos(psi).sum(axis=1)
    z_tip = ch.z0 + d0 + ch.L * np.sin(psi).sum(axis=1)
    err = np.sqrt((r_tip * np.cos(PHI_best) - x) ** 2 + (r_tip * np.sin(PHI_best) - y) ** 2
                  + (z_tip - z) ** 2)
    return {'fast': fast, 'q': q, 'branch': branch, 'elbows': np.stack([e1, e2], axis=1),
            'h': best_h, 'd': d0, 'err': err}
