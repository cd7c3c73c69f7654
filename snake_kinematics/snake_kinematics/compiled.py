"""
The IK kernels compiled by numba: one entry per use, one scalar source.

Each entry is built from the same scalar source the plain-Python reference runs
(construction.py, intervals.py, newton.py, policy.py).

Entries (all nopython, nogil; cv is the chain vector as a float64 array):

- `solve_one(cv, x, y, z, sq, w, has_held, held, grid) -> out (ROW,)`: the default policy
  for one target; out as described by the OUT_* indices.
- `solve_rows(cv, P, S, w, has_held, held, grid, out)`: the same for every row of P (N, 3)
  with seeds S (N, 6), into out (N, ROW), on the calling thread.
  The policy's working tables are made once per call (not per row). It releases the GIL:
  IkSolver.solve_batch runs it on chunks of rows from several Python threads.
- `solve_fast(cv, grid, w, p, sq, held, q) -> (status, branch, e1, e2, h, insertion,
  error_m, cost)`: `IkSolver.solve`'s whole default path in one call: checks the target p
  (3,) and the seed sq (6,) (status NON_FINITE / BAD_SEED, the caller then raises as its
  general path does), runs the policy with the insertion held at `held` (m) or free (nan),
  writes q into q (6,); status NONE when no member is admissible (the caller's fallback).
  Compiled for writable 1-D float64 arrays, contiguous or strided, only, so it never
  compiles on a request (anything else raises TypeError after a slow signature search:
  IkSolver.solve checks its arguments first and gives the others to its general path).
- `family_arrays(cv, x, y, z, ds) -> (rows (M, 10), intervals (K, 2))`: intervals.family_rows
  at the insertions ds (array, m).
- `family_samples(cv, x, y, z, ds, n_h) -> (q (K, 6), meta (K, 6))`: the family at ds
  sampled as IkFamily.configurations(n_h) does (the same counts per interval, numpy's
  linspace arithmetic, family.configurations_of's formulas in scalar form); meta columns
  branch, e1, e2, h (m), insertion (m), member index. The planner's and teleop's family
  search in one call.
- `family_samples_many(cv, P, ds, n_h) -> (q, meta, counts (N,))`: family_samples of every
  row of P (N, 3), one after the other (the planner's via-points in one call).
- `dls(dh, target, q0, lo, hi, iters, tol, damping, max_step, best_q) -> error (m)`:
  dls_kernel.clamped_dls, the clamped DLS search of the fallback and of the nearest
  reachable point (jacobian.dls_refine, jacobian.nearest_reachable).

The on-disk cache lives in $SNAKE_NUMBA_CACHE_DIR, else $NUMBA_CACHE_DIR, else the build
tree ($SNAKE_ROOT/build/numba-cache when run through ./snake; `./snake setup` fills it),
else ~/.cache/snake_kinematics/numba; a sub-directory per hash of the kernel sources, so an
edited kernel never loads stale machine code. `warm_up()` compiles (or loads) every entry;
importing solver.py starts it on a thread and making an IkSolver waits for it, so a node
has its kernels before its first request.
No rclpy.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba
from numba import njit
from numba.extending import register_jitable
import numpy as np

from .construction import (A2, BEND_HI, BEND_LO, C_STRAIGHT, D_HI, D_LO, joint_values, L,
                           LIMIT_SNAP, OFF, PHI_HI, PHI_LO, REACH, tip_error, VECTOR_SIZE, Z0)
from .dls_kernel import clamped_dls
from .intervals import family_rows
from .kernel_warm_up import KernelWarmUp
from .policy import best_member, best_member_in, workspace

_HERE = Path(__file__).resolve().parent
_SOURCES = ('construction.py', 'intervals.py', 'newton.py', 'policy.py', 'dls_kernel.py',
            'compiled.py')


def cache_dir() -> Path:
    """Where the compiled kernels are cached (see the module docstring)."""
    digest = hashlib.sha256(b''.join((_HERE / f).read_bytes() for f in _SOURCES)).hexdigest()[:16]
    base = os.environ.get('SNAKE_NUMBA_CACHE_DIR') or os.environ.get('NUMBA_CACHE_DIR')
    if not base:
        root = os.environ.get('SNAKE_ROOT')
        base = (Path(root) / 'build' / 'numba-cache' if root
                else Path.home() / '.cache' / 'snake_kinematics' / 'numba')
    return Path(base) / f'{numba.__version__}-{digest}'


CACHE_DIR = cache_dir()
CACHE_DIR.mkdir(parents=True, exist_ok=True)
numba.config.CACHE_DIR = str(CACHE_DIR)   # read when the dispatchers below are made

# out row layout
OUT_FOUND, OUT_COST, OUT_BRANCH, OUT_E1, OUT_E2, OUT_H, OUT_Q, OUT_ERR = 0, 1, 2, 3, 4, 5, 6, 12
ROW = 13
#: OUT_FOUND values: an admissible member was found / none (the caller's fallback) / the
#: target is not finite (the caller raises).
FOUND, NONE, NON_FINITE, BAD_SEED = 1.0, 0.0, -1.0, -2.0


@njit(cache=True, nogil=True)
def policy(cv, x, y, z, sq, w, has_held, held, grid):
    """
    Run policy.best_member with the seed as a 6-tuple (one compiled copy of the policy).

    The single-target entries call this function, so the policy is compiled once for them,
    whatever the layouts of their arrays; `solve_rows` has the other copy, inlined into its
    loop with the working tables made once per call.
    """
    return best_member(cv, x, y, z, sq, w, has_held, held, grid)


@register_jitable
def _write(cv, x, y, z, r, out, i):
    """Write the policy's answer r (best_member's tuple) for target (x, y, z) as out row i."""
    (found, c, branch, e1, e2, d, h, phi, t1, t2, t3, t4) = r
    if not found:
        out[i, OUT_FOUND] = NONE
        return
    q = joint_values(cv, d, phi, t1, t2, t3, t4)
    out[i, OUT_FOUND] = FOUND
    out[i, OUT_COST] = c
    out[i, OUT_BRANCH] = branch
    out[i, OUT_E1] = e1
    out[i, OUT_E2] = e2
    out[i, OUT_H] = h
    for k in range(6):
        out[i, OUT_Q + k] = q[k]
    out[i, OUT_ERR] = tip_error(cv, q[0], q[1], q[2], q[3], q[4], q[5], x, y, z)


@njit(cache=True, nogil=True)
def solve_one(cv, x, y, z, sq, w, has_held, held, grid):
    """Return the default policy's answer for one target as an out row (ROW,)."""
    out = np.empty((1, ROW))
    if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
        out[0, OUT_FOUND] = NON_FINITE
    else:
        _write(cv, x, y, z, policy(cv, x, y, z, (sq[0], sq[1], sq[2], sq[3], sq[4], sq[5]), w,
                                   has_held, held, grid), out, 0)
    return out[0]


@njit(cache=True, nogil=True)
def solve_rows(cv, P, S, w, has_held, held, grid, out):
    """
    Write the default policy's answer for every row of P (N, 3) from seeds S (N, 6) to out.

    The policy is inlined into the loop (policy.best_member_in) and its working tables are
    made once for all rows, not once per row.
    """
    cand, order, chords, ds = workspace(len(grid))
    for i in range(P.shape[0]):
        x, y, z = P[i, 0], P[i, 1], P[i, 2]
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            out[i, OUT_FOUND] = NON_FINITE
            continue
        sq = S[i]
        _write(cv, x, y, z, best_member_in(cv, x, y, z, (sq[0], sq[1], sq[2], sq[3], sq[4],
                                                         sq[5]), w, has_held, held, grid,
                                           cand, order, chords, ds), out, i)


@njit(cache=True, nogil=True)
def solve_fast(cv, grid, w, p, sq, held, q):
    """
    Run the default policy for one target in one compiled call.

    The default policy for one target p (3,) from the seed sq (6,), held insertion `held`
    (m, nan = free); q (6,) receives the answer. (status, branch, e1, e2, h, insertion,
    error_m, cost) with status FOUND, NONE, NON_FINITE or BAD_SEED (then the rest is 0).
    """
    if p.size != 3 or not (np.isfinite(p[0]) and np.isfinite(p[1]) and np.isfinite(p[2])):
        return NON_FINITE, 0, 0, 0, 0.0, 0.0, 0.0, 0.0
    if sq.size != 6 or q.size != 6:
        return BAD_SEED, 0, 0, 0, 0.0, 0.0, 0.0, 0.0
    for k in range(6):
        if not np.isfinite(sq[k]):
            return BAD_SEED, 0, 0, 0, 0.0, 0.0, 0.0, 0.0
    x, y, z = p[0], p[1], p[2]
    has_held = not np.isnan(held)
    (found, c, branch, e1, e2, d, h, phi, t1, t2, t3, t4) = policy(
        cv, x, y, z, (sq[0], sq[1], sq[2], sq[3], sq[4], sq[5]), w, has_held,
        held if has_held else 0.0, grid)
    if not found:
        return NONE, 0, 0, 0, 0.0, 0.0, 0.0, 0.0
    v = joint_values(cv, d, phi, t1, t2, t3, t4)
    for k in range(6):
        q[k] = v[k]
    err = tip_error(cv, v[0], v[1], v[2], v[3], v[4], v[5], x, y, z)
    return FOUND, branch, e1, e2, h, v[0], err, c


@njit(cache=True, nogil=True)
def family_arrays(cv, x, y, z, ds):
    """intervals.family_rows as arrays: rows (M, 10) float, intervals (K, 2)."""
    rows, ivs = family_rows(cv, x, y, z, ds)
    R = np.empty((len(rows), 10))
    for i in range(len(rows)):
        r = rows[i]
        R[i, 0], R[i, 1], R[i, 2], R[i, 3], R[i, 4] = r[0], r[1], r[2], r[3], r[4]
        R[i, 5], R[i, 6], R[i, 7], R[i, 8], R[i, 9] = r[5], r[6], r[7], r[8], r[9]
    V = np.empty((len(ivs), 2))
    for i in range(len(ivs)):
        V[i, 0], V[i, 1] = ivs[i]
    return R, V


@njit(cache=True, nogil=True)
def _sample_count(n_h, a, b, total):
    """Return the sample count of an interval [a, b] (m) of a member of admissible length total."""
    if b - a <= 0.0:
        return 1
    if total > 0:
        return max(2, int(np.rint(n_h * (b - a) / total)))
    return 2


@njit(cache=True, nogil=True)
def family_samples(cv, x, y, z, ds, n_h):
    """
    Sample the family of (x, y, z) (m) at the insertions ds (m) as IkFamily.configurations.

    (q (K, 6), meta (K, 6): branch, e1, e2, h, insertion, member); see the module docstring.
    """
    rows, ivs = family_rows(cv, x, y, z, ds)
    total_n = 0
    for r in rows:
        total = 0.0
        for j in range(r[8], r[8] + r[9]):
            total += ivs[j][1] - ivs[j][0]
        for j in range(r[8], r[8] + r[9]):
            total_n += _sample_count(n_h, ivs[j][0], ivs[j][1], total)
    q = np.empty((total_n, 6))
    meta = np.empty((total_n, 6))
    axis = x == 0.0 and y == 0.0
    row = 0
    for m in range(len(rows)):
        r = rows[m]
        d, branch, e1, e2 = r[0], float(r[1]), float(r[6]), float(r[7])
        total = 0.0
        for j in range(r[8], r[8] + r[9]):
            total += ivs[j][1] - ivs[j][0]
        if axis:
            phi = 0.0 if branch > 0 else np.pi
        else:
            phi = np.arctan2(y, x) if branch > 0 else np.arctan2(-y, -x)
        cr = np.hypot(x, y) * branch - cv[A2]
        cz = z - cv[Z0] - d
        D = np.hypot(cr, cz)
        gamma = np.arctan2(cz, cr) if D > 0 else 0.0
        hd = 0.5 * D
        for j in range(r[8], r[8] + r[9]):
            lo, hi = ivs[j]
            count = _sample_count(n_h, lo, hi, total)
            div = float(max(count - 1, 1))
            delta = hi - lo
            step = delta / div
            for i in range(count):
                if count == 1:
                    h = lo
                elif i == count - 1:
                    h = hi
                elif step == 0:
                    h = i / div * delta + lo
                else:
                    h = i * step + lo
                s = np.hypot(hd, h)
                c = s / (2 * cv[L])
                beta = np.arccos(1.0 if c > C_STRAIGHT else c)
                al = np.arctan2(h, hd)
                t = (np.pi - np.mod(np.pi - (gamma + al + e1 * beta), 2 * np.pi),
                     -2 * e1 * beta, -2 * al + (e1 + e2) * beta, -2 * e2 * beta)
                q[row, 0] = d
                q[row, 1] = phi - cv[OFF]
                for k in range(4):
                    v, blo, bhi = t[k], cv[BEND_LO + k], cv[BEND_HI + k]
                    if blo - LIMIT_SNAP <= v <= bhi + LIMIT_SNAP:
                        v = min(max(v, blo), bhi)
                    q[row, 2 + k] = v - cv[OFF + 1 + k]
                meta[row, 0], meta[row, 1], meta[row, 2] = branch, e1, e2
                meta[row, 3], meta[row, 4], meta[row, 5] = h, d, m
                row += 1
    return q, meta


@njit(cache=True, nogil=True)
def family_samples_many(cv, P, ds, n_h):
    """
    Run family_samples for every row of P (N, 3) (m) at the insertions ds (m).

    (q (K, 6), meta (K, 6), counts (N,)): the rows' samples one after the other, row i's
    counts[i] of them (its own family_samples call, so the same numbers).
    """
    n = P.shape[0]
    counts = np.empty(n, np.int64)
    qs = []
    metas = []
    total = 0
    for i in range(n):
        q, meta = family_samples(cv, P[i, 0], P[i, 1], P[i, 2], ds, n_h)
        qs.append(q)
        metas.append(meta)
        counts[i] = q.shape[0]
        total += q.shape[0]
    Q = np.empty((total, 6))
    M = np.empty((total, 6))
    row = 0
    for i in range(n):
        Q[row:row + counts[i]] = qs[i]
        M[row:row + counts[i]] = metas[i]
        row += counts[i]
    return Q, M, counts


@njit(cache=True, nogil=True)
def dls(dh, target, q0, lo, hi, iters, tol, damping, max_step, best_q):
    return clamped_dls(dh, target, q0, lo, hi, iters, tol, damping, max_step, best_q)


def _compile_all() -> None:
    """
    Call every entry once for the argument types the solver passes.

    (The code depends on the types only, not on a model's values.)
    """
    cv = np.zeros(VECTOR_SIZE)
    cv[L], cv[REACH] = 0.02, 0.08
    cv[D_LO], cv[D_HI], cv[PHI_LO], cv[PHI_HI] = -0.01, 0.01, -3.0, 3.0
    w, sq, grid = np.ones(6), np.zeros(6), np.linspace(-0.01, 0.01, 5)
    x, y, z = 0.03, 0.01, 0.05
    for has_held, held in ((False, 0.0), (True, 0.0)):
        solve_one(cv, x, y, z, sq, w, has_held, held, grid)
        out = np.empty((1, ROW))
        solve_rows(cv, np.array([[x, y, z]]), sq[None, :], w, has_held, held, grid, out)
    family_arrays(cv, x, y, z, grid)
    family_samples(cv, x, y, z, grid, 12)
    family_samples_many(cv, np.array([[x, y, z]]), grid, 12)
    p, q = np.array([x, y, z]), np.empty(6)
    strided_p, strided_sq = np.zeros((3, 2))[:, 0], np.zeros((6, 2))[:, 0]
    strided_p[:] = p
    for pp in (p, strided_p):              # contiguous and strided rows (C and A layout)
        for ss in (sq, strided_sq):
            solve_fast(cv, grid, w, pp, ss, np.nan, q)
    solve_fast.disable_compile()   # other argument types: TypeError, the general path
    dh = np.zeros((5, 6))
    dh[4, 0] = 1.0
    dls(dh, p, np.zeros(6), -np.ones(6), np.ones(6), 2, 0.0, 1e-3, 0.2, np.empty(6))


#: this module's warm-up (kernel_warm_up.py): started at import of solver.py, waited for by
#: IkSolver, so a node has its kernels before its first request
WARM_UP = KernelWarmUp(_compile_all, 'snake-ik-warm-up')

#: compile or load every entry (once per process; the seconds), the same on a thread, wait
warm_up, start_warm_up, wait_warm = WARM_UP.run, WARM_UP.start, WARM_UP.wait
