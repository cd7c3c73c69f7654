"""
The compiled teleoperation kernels: tip FK, the local projection and a candidate's checks.

numba entries (nopython, nogil) with the scalar arithmetic of the numpy reference
(tip_kinematics.py, teleop_guide.project, teleop_checks.verify_numpy) in the same order where
it matters, so the two paths agree to rounding (snake_planner/test/test_teleop_compiled.py
runs the same cycles through both):

- `tip_fk(chain, Q, out)`: the tips (K, 3) m of configurations Q (K, 6) (tip_positions);
- `tip_point(chain, q, out)`: the tip (3,) m of one configuration (tip_jacobian's);
- `project_point(chain, lim, q_seed, p, iterations, q_out) -> bool`: teleop_guide.project
  (least-joint-time Gauss-Newton onto tip p, joints at a limit frozen);
- `verify(...) -> (code, n)`: the checks of one candidate setpoint (limits, velocity,
  acceleration, the braking sequence, its tip FK, tip steps, the line distance, clearance by
  snake_planner.compiled.clearance_rows) writing the sequence [q, q_c, plan...] into a buffer;
- `try_point(...)`: project_point then verify, one call per tried speed;
- `search_line(...)`: the whole speed search of a cycle on a line without a guide
  (teleop_motions.LineSearch.search: the local step, the family IK by
  snake_kinematics.compiled.solve_fast, the refinement), or a bail-out to the Python search
  where the family IK or the clearance needs the general path.

Array layouts (model order, SI; base_link):
- chain (3, 6): DH a, d, theta of the P5R chain;
- lim (LIM_ROWS, 6): LIM_LOWER, LIM_UPPER (m, rad), LIM_VEL (velocity limit * safety),
  LIM_ACC (acceleration limit * dt * safety: the largest velocity change per cycle),
  LIM_DISP (CollisionWorld's displacement bound weights, m per m or rad), LIM_W
  (the joint-time metric, v_max^2);
- par (PAR_SIZE,): PAR_DT (s), PAR_TIP_STEP (max tip step per cycle * safety, m),
  PAR_PLAN_TOL and PAR_STOP (m), PAR_TIP_ACC (m/s^2), PAR_MARGIN (m), PAR_OBSTACLES (1.0 if
  any), PAR_LINE (1.0 if a line check), PAR_ANCHOR (3: the line's anchor, m), PAR_U (3: its
  unit direction).

The on-disk cache is a sub-directory of snake_kinematics.compiled's, named by the hash of this
file and snake_planner/compiled.py (numba keys a cached entry on its own file only, and these
entries call the clearance kernel); `warm_up()` compiles or loads the entries,
`start_warm_up()` does so on a thread (at import of teleop_checks.py) and `wait_warm()` waits
for it (before a compiled TeleopCore's first cycle). No rclpy.
"""
from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numba
from numba import njit
import numpy as np
from snake_description import default_model
from snake_kinematics import compiled as ik_kernels
from snake_kinematics.kernel_warm_up import KernelWarmUp
from snake_kinematics.solver import solver_of

from . import compiled as clearance_kernels

_HERE = Path(__file__).resolve().parent
_DIGEST = hashlib.sha256(b''.join((_HERE / f).read_bytes()
                                  for f in ('teleop_kernels.py', 'compiled.py'))).hexdigest()[:16]
CACHE_DIR = Path(ik_kernels.CACHE_DIR) / f'teleop-{_DIGEST}'
CACHE_DIR.mkdir(parents=True, exist_ok=True)
_SAVED_CACHE_DIR = numba.config.CACHE_DIR
numba.config.CACHE_DIR = str(CACHE_DIR)   # read when the dispatchers below are made

LIM_LOWER, LIM_UPPER, LIM_VEL, LIM_ACC, LIM_DISP, LIM_W = range(6)
LIM_ROWS = 6
PAR_DT, PAR_TIP_STEP, PAR_PLAN_TOL, PAR_STOP, PAR_TIP_ACC, PAR_MARGIN = range(6)
PAR_OBSTACLES, PAR_LINE, PAR_ANCHOR, PAR_U = 6, 7, 8, 11
PAR_SIZE = 14
#: verify's codes: passed, or the failed check (teleop_checks.KINDS[code]); CODE_COAL: the
#: clearance needs coal for a pair the kernel cannot decide (the caller finishes that check)
CODE_OK, CODE_LIMITS, CODE_VELOCITY, CODE_ACCELERATION, CODE_TIP_SPEED, CODE_LINE = range(6)
CODE_CLEARANCE, CODE_COAL = 6, 7
#: search_line's statuses; REFINE_STEPS: its bisection steps (teleop_motions.REFINE)
SEARCH_NONE, SEARCH_FOUND, SEARCH_BAIL = 0, 1, 8
REFINE_STEPS = 2


@njit(cache=True, nogil=True)
def _tip(chain, Q, k, out, j):
    """Write the tip (m, base_link) of configuration Q[k] into out[j] (tip_positions' sums)."""
    phi = Q[k, 1] + chain[2, 1]
    psi = 0.0
    rs = 0.0
    zs = 0.0
    for i in range(2, 6):
        psi += Q[k, i] + chain[2, i]
        rs += chain[0, i] * math.cos(psi)
        zs += chain[0, i] * math.sin(psi)
    r = chain[0, 1] + rs
    out[j, 0] = r * math.cos(phi)
    out[j, 1] = r * math.sin(phi)
    out[j, 2] = chain[1, 0] + Q[k, 0] + zs


@njit(cache=True, nogil=True)
def tip_fk(chain, Q, out):
    """Fill out (K, 3) with the tips (m, base_link) of configurations Q (K, 6)."""
    for k in range(Q.shape[0]):
        _tip(chain, Q, k, out, k)


@njit(cache=True, nogil=True)
def _tip_jacobian(chain, q, J):
    """Return the tip (x, y, z) m of q (6,), its Jacobian (3, 6) into J (tip_jacobian's)."""
    phi = q[1] + chain[2, 1]
    c, s = math.cos(phi), math.sin(phi)
    psi = q[2] + chain[2, 2]
    ac0, as0 = chain[0, 2] * math.cos(psi), chain[0, 2] * math.sin(psi)
    psi += q[3] + chain[2, 3]
    ac1, as1 = chain[0, 3] * math.cos(psi), chain[0, 3] * math.sin(psi)
    psi += q[4] + chain[2, 4]
    ac2, as2 = chain[0, 4] * math.cos(psi), chain[0, 4] * math.sin(psi)
    psi += q[5] + chain[2, 5]
    ac3, as3 = chain[0, 5] * math.cos(psi), chain[0, 5] * math.sin(psi)
    r = chain[0, 1] + ac0 + ac1 + ac2 + ac3
    dr0 = -(as0 + as1 + as2 + as3)
    dr1 = -(as1 + as2 + as3)
    dr2 = -(as2 + as3)
    dr3 = -as3
    J[0, 0], J[0, 1], J[0, 2], J[0, 3], J[0, 4], J[0, 5] = (0.0, -r * s, dr0 * c, dr1 * c,
                                                            dr2 * c, dr3 * c)
    J[1, 0], J[1, 1], J[1, 2], J[1, 3], J[1, 4], J[1, 5] = (0.0, r * c, dr0 * s, dr1 * s,
                                                            dr2 * s, dr3 * s)
    J[2, 0], J[2, 1] = 1.0, 0.0
    J[2, 2] = ac0 + ac1 + ac2 + ac3
    J[2, 3] = ac1 + ac2 + ac3
    J[2, 4] = ac2 + ac3
    J[2, 5] = ac3
    z = chain[1, 0] + q[0] + as0 + as1 + as2 + as3
    return r * c, r * s, z


@njit(cache=True, nogil=True)
def _tip_of(chain, q):
    """Return the tip (x, y, z) m of q (6,): _tip_jacobian's tip, without the Jacobian."""
    phi = q[1] + chain[2, 1]
    psi = q[2] + chain[2, 2]
    ac0, as0 = chain[0, 2] * math.cos(psi), chain[0, 2] * math.sin(psi)
    psi += q[3] + chain[2, 3]
    ac1, as1 = chain[0, 3] * math.cos(psi), chain[0, 3] * math.sin(psi)
    psi += q[4] + chain[2, 4]
    ac2, as2 = chain[0, 4] * math.cos(psi), chain[0, 4] * math.sin(psi)
    psi += q[5] + chain[2, 5]
    ac3, as3 = chain[0, 5] * math.cos(psi), chain[0, 5] * math.sin(psi)
    r = chain[0, 1] + ac0 + ac1 + ac2 + ac3
    z = chain[1, 0] + q[0] + as0 + as1 + as2 + as3
    return r * math.cos(phi), r * math.sin(phi), z


@njit(cache=True, nogil=True)
def tip_point(chain, q, out):
    """Write the tip (3,) m of q (6,) into out (tip_kinematics.tip_jacobian's arithmetic)."""
    out[0], out[1], out[2] = _tip_of(chain, q)


@njit(cache=True, nogil=True)
def project_point(chain, lim, q_seed, p, iterations, q):
    """
    Project q_seed (6,) onto tip p (3,) m inside the joint limits, into q (6,).

    teleop_guide.project: Gauss-Newton in the joint-time metric lim[LIM_W], joints pressed
    against a limit frozen; True if q reaches p to 1e-12 m, False where it does not (or the
    3 x 3 system is singular). The products and the 3 x 3 solve are numpy's (BLAS dot, LAPACK
    gesv, as numba calls them), so the steps are the reference's bit for bit: at a singular
    pose (q = 0) the solve amplifies any rounding difference beyond 1e-12.
    """
    n = q.shape[0]
    free = np.ones(n, np.bool_)
    for i in range(n):
        q[i] = min(max(q_seed[i], lim[LIM_LOWER, i]), lim[LIM_UPPER, i])
    J = np.empty((3, n))
    JW = np.empty((3, n))
    err = np.empty(3)
    q_new = np.empty(n)
    for _ in range(iterations):
        tx, ty, tz = _tip_jacobian(chain, q, J)
        err[0], err[1], err[2] = p[0] - tx, p[1] - ty, p[2] - tz
        if np.dot(err, err) < 1e-24:
            return True
        for r in range(3):
            for j in range(n):
                JW[r, j] = J[r, j] * (lim[LIM_W, j] if free[j] else 0.0)
        A = np.dot(JW, J.T)
        for r in range(3):
            A[r, r] += 1e-12
        try:
            dq = np.dot(JW.T, np.linalg.solve(A, err))
        except Exception:   # numpy's LinAlgError: singular
            return False
        out = False
        for j in range(n):
            q_new[j] = q[j] + dq[j]
            if q_new[j] < lim[LIM_LOWER, j] or q_new[j] > lim[LIM_UPPER, j]:
                free[j] = False
                out = True
        if out:
            if free.sum() < 3:
                return False
            for j in range(n):
                q_new[j] = min(max(q_new[j], lim[LIM_LOWER, j]), lim[LIM_UPPER, j])
        q[:] = q_new
    tx, ty, tz = _tip_jacobian(chain, q, J)
    err[0], err[1], err[2] = p[0] - tx, p[1] - ty, p[2] - tz
    return np.dot(err, err) < 1e-24


@njit(cache=True, nogil=True)
def verify(chain, lim, par, q_c, q, qd, joints, radius, kinds, cores, frames, dims, tris,
           planes, edges, offs, seq, tips, info, pts, exact, need, dist, arg):
    """
    Check sending q_c (6,) after the setpoint q with velocity qd: (code, n).

    teleop_checks.verify_numpy's checks in its order; code CODE_OK or the failed check's,
    n the braking sequence's length. seq (N, 6) receives [q, q_c, plan (n rows)] (N at
    least n + 2: the caller sizes it from the limits), tips (N, 3) their tips. With
    CODE_COAL every other check has passed and the clearance of seq[:n + 2] needs coal.
    With CODE_OK, info (7,) receives what the cycle reports of q_c: its exact clearance (m;
    inf without obstacles, nan where coal decides a pair), its tip by tip_point's arithmetic
    and by tip_fk's (m; they differ in the last bits, like tip_jacobian and tip_positions).
    pts, exact, need, dist, arg: clearance_rows' outputs for N rows (scratch).
    """
    nj = q.shape[0]
    for j in range(nj):
        if q_c[j] < lim[LIM_LOWER, j] or q_c[j] > lim[LIM_UPPER, j]:
            return CODE_LIMITS, 0
    dt = par[PAR_DT]
    qd_c = np.empty(nj)
    for j in range(nj):
        qd_c[j] = (q_c[j] - q[j]) / dt
    for j in range(nj):
        if abs(qd_c[j]) > lim[LIM_VEL, j]:
            return CODE_VELOCITY, 0
    for j in range(nj):
        if abs(qd_c[j] - qd[j]) > lim[LIM_ACC, j]:
            return CODE_ACCELERATION, 0
    top = 0.0
    moving = False
    for j in range(nj):
        top = max(top, abs(qd_c[j]) / lim[LIM_ACC, j])
        moving = moving or qd_c[j] != 0.0
    n = int(math.ceil(top - 1e-12)) if moving else 0
    seq[0, :] = q
    seq[1, :] = q_c
    for k in range(1, n + 1):
        f = 1.0 - k / n
        for j in range(nj):
            v = seq[k, j] + qd_c[j] * f * dt       # numpy's order: (qd_c * f) * dt
            seq[k + 1, j] = v
            if v < lim[LIM_LOWER, j] or v > lim[LIM_UPPER, j]:
                return CODE_LIMITS, 0
    rows = n + 2
    for k in range(rows):
        _tip(chain, seq, k, tips, k)
    step_max = par[PAR_TIP_STEP]
    travel = 0.0
    for k in range(1, rows):
        dx = tips[k, 0] - tips[k - 1, 0]
        dy = tips[k, 1] - tips[k - 1, 1]
        dz = tips[k, 2] - tips[k - 1, 2]
        step = math.sqrt(dx * dx + dy * dy + dz * dz)
        if step > step_max:
            return CODE_TIP_SPEED, 0
        if k >= 2:
            travel += step
    if par[PAR_LINE] != 0.0 and n > 0:
        ax, ay, az = par[PAR_ANCHOR], par[PAR_ANCHOR + 1], par[PAR_ANCHOR + 2]
        ux, uy, uz = par[PAR_U], par[PAR_U + 1], par[PAR_U + 2]
        off = False
        for k in range(2, rows):
            dx, dy, dz = tips[k, 0] - ax, tips[k, 1] - ay, tips[k, 2] - az
            along = dx * ux + dy * uy + dz * uz
            ex, ey, ez = dx - along * ux, dy - along * uy, dz - along * uz
            if math.sqrt(ex * ex + ey * ey + ez * ez) > par[PAR_PLAN_TOL]:
                off = True
        if off or travel > par[PAR_STOP]:
            return CODE_LINE, 0
    if par[PAR_OBSTACLES] == 0.0:
        info[0] = math.inf
        _passed(chain, q_c, info)
        return CODE_OK, n
    move = 0.0
    for j in range(nj):
        move += abs(q_c[j] - q[j]) * lim[LIM_DISP, j]
    ahead = 2.0 * move + (move / dt) ** 2 / (2.0 * par[PAR_TIP_ACC])
    margin = par[PAR_MARGIN]
    pending = clearance_kernels.clearance_rows(
        seq[:rows], joints, radius, kinds, cores, frames, dims, tris, planes, edges, offs,
        margin + ahead + 1e-3, margin, pts[:rows], exact[:rows], need[:rows], dist[:rows],
        arg[:rows])
    if pending:
        return CODE_COAL, n
    first = margin + ahead if dist[1] < dist[0] else margin
    if dist[1] < first:
        return CODE_CLEARANCE, 0
    for k in range(2, rows):
        if dist[k] < margin:
            return CODE_CLEARANCE, 0
    pending = clearance_kernels.clearance_rows(
        seq[1:2], joints, radius, kinds, cores, frames, dims, tris, planes, edges, offs,
        math.inf, -math.inf, pts[:1], exact[:1], need[:1], dist[:1], arg[:1])
    info[0] = math.nan if pending else dist[0]
    _passed(chain, q_c, info)
    return CODE_OK, n


@njit(cache=True, nogil=True)
def _passed(chain, q_c, info):
    """Write the tip of a passing candidate into info[1:4] (tip_point's arithmetic)."""
    info[1], info[2], info[3] = _tip_of(chain, q_c)
    one = q_c.reshape(1, q_c.shape[0])
    _tip(chain, one, 0, info.reshape(1, 7)[:, 4:7], 0)


@njit(cache=True, nogil=True)
def try_point(chain, lim, par, q_seed, p, iterations, q, qd, joints, radius, kinds, cores,
              frames, dims, tris, planes, edges, offs, seq, tips, info, pts, exact, need, dist,
              arg):
    """
    Project q_seed onto tip p, then verify the result after q (velocity qd): (code, n).

    code -1 where the projection does not reach p (teleop_guide.project's None), else
    verify's (the candidate in seq[1]).
    """
    if not project_point(chain, lim, q_seed, p, iterations, seq[1]):
        return -1, 0
    q_c = seq[1].copy()
    return verify(chain, lim, par, q_c, q, qd, joints, radius, kinds, cores, frames, dims,
                  tris, planes, edges, offs, seq, tips, info, pts, exact, need, dist, arg)


@njit(cache=True, nogil=True)
def _try_speed(chain, lim, par, sp, q, qd, line_s, along, goal, to_goal, family_first, cv,
               grid, w_ik, joints, radius, kinds, cores, frames, dims, tris, planes, edges,
               offs, seq, tips, info, pts, exact, need, dist, arg, p, q_fam):
    """
    One speed sp (m/s) of search_line: (code, n, landed, family).

    code CODE_OK (the candidate in seq, its tip point in p), a failed check's code, or
    SEARCH_BAIL where the family IK needs the general path (teleop_motions.LineSearch then
    runs the whole search in Python).
    """
    dt = par[PAR_DT]
    land = to_goal and sp * dt >= along
    if land:
        p[0], p[1], p[2] = goal[0], goal[1], goal[2]
    else:
        s = line_s + sp * dt
        for k in range(3):
            p[k] = par[PAR_ANCHOR + k] + s * par[PAR_U + k]
    failure = -1
    for m in range(2):
        family = (m == 0) == family_first
        if family:
            r = ik_kernels.solve_fast(cv, grid, w_ik, p, q, math.nan, q_fam)
            if r[0] != ik_kernels.FOUND:
                return SEARCH_BAIL, 0, land, family
            code, n = verify(chain, lim, par, q_fam, q, qd, joints, radius, kinds, cores,
                             frames, dims, tris, planes, edges, offs, seq, tips, info, pts,
                             exact, need, dist, arg)
        else:
            code, n = try_point(chain, lim, par, q, p, 6, q, qd, joints, radius, kinds, cores,
                                frames, dims, tris, planes, edges, offs, seq, tips, info, pts,
                                exact, need, dist, arg)
            if code < 0:
                continue
        if code == CODE_COAL:
            return SEARCH_BAIL, 0, land, family
        if code == CODE_OK:
            return CODE_OK, n, land, family
        if failure < 0:
            failure = code
    return (failure if failure >= 0 else CODE_VELOCITY), 0, land, family_first


@njit(cache=True, nogil=True)
def search_line(chain, lim, par, speeds, start, q, qd, line_s, along, goal, to_goal,
                family_first,
                cv, grid, w_ik, joints, radius, kinds, cores, frames, dims, tris, planes, edges,
                offs, seq, tips, info, pts, exact, need, dist, arg, best_seq, best_info, out):
    """
    teleop_motions.LineSearch.search without a guide, in one call: (status, n, failure, family).

    speeds (S,) m/s in the order tried, from index start on (the ones before failed: the
    refinement above speeds[start] uses speeds[start - 1]), q / qd the setpoint and its
    velocity, line_s the line parameter of the setpoint (m), along the goal's parameter
    minus line_s (m; to_goal:
    the line ends at goal (3,)), family_first: the method tried first; cv, grid, w_ik
    (IkSolver.fast_arguments) for the family IK. status SEARCH_FOUND: best_seq holds
    [q, q_c, plan (n rows)], best_info its info (verify's), out (5,) its tip point (3),
    landed and speed; SEARCH_NONE: no speed passed; failure: the last failed check's code of
    the speeds from start tried before the best (-1: none failed);
    SEARCH_BAIL: something needs the general path (nothing of it kept). family: the method
    that made the best (family_first when none).
    """
    p = np.empty(3)
    q_fam = np.empty(q.shape[0])
    status, failure, n_best = SEARCH_NONE, -1, 0
    S = speeds.shape[0]
    for i in range(start, S):
        sp = speeds[i]
        code, n, land, fam = _try_speed(chain, lim, par, sp, q, qd, line_s, along, goal,
                                        to_goal, family_first, cv, grid, w_ik, joints, radius,
                                        kinds, cores, frames, dims, tris, planes, edges, offs,
                                        seq, tips, info, pts, exact, need, dist, arg, p, q_fam)
        if code == SEARCH_BAIL:
            return SEARCH_BAIL, 0, 0, family_first
        if code != CODE_OK:
            failure = code
            continue
        family_first = fam
        status, n_best = SEARCH_FOUND, n
        best_seq[:n + 2] = seq[:n + 2]
        best_info[:] = info
        out[0], out[1], out[2], out[3], out[4] = p[0], p[1], p[2], 1.0 if land else 0.0, sp
        if i > 0 and speeds[i - 1] > sp:     # refine between this and the failed one above
            lo, hi = sp, speeds[i - 1]
            for _ in range(REFINE_STEPS):
                mid = 0.5 * (lo + hi)
                code, n, land, fam = _try_speed(
                    chain, lim, par, mid, q, qd, line_s, along, goal, to_goal, family_first,
                    cv, grid, w_ik, joints, radius, kinds, cores, frames, dims, tris, planes,
                    edges, offs, seq, tips, info, pts, exact, need, dist, arg, p, q_fam)
                if code == SEARCH_BAIL:
                    return SEARCH_BAIL, 0, 0, family_first
                if code != CODE_OK:
                    hi = mid
                else:
                    lo = mid
                    family_first = fam
                    n_best = n
                    best_seq[:n + 2] = seq[:n + 2]
                    best_info[:] = info
                    out[0], out[1], out[2] = p[0], p[1], p[2]
                    out[3], out[4] = 1.0 if land else 0.0, mid
        break
    return status, n_best, failure, family_first


numba.config.CACHE_DIR = _SAVED_CACHE_DIR


def _compile_all() -> None:
    """Call every entry once with the argument types Checker passes (the clearance's first)."""
    clearance_kernels.warm_up()
    chain = np.zeros((3, 6))
    chain[0, 1:] = 0.05
    lim = np.ones((LIM_ROWS, 6))
    lim[LIM_LOWER] = -1.0
    par = np.zeros(PAR_SIZE)
    par[PAR_DT] = 0.01
    par[PAR_TIP_STEP] = par[PAR_PLAN_TOL] = par[PAR_STOP] = par[PAR_TIP_ACC] = 1.0
    par[PAR_OBSTACLES] = par[PAR_LINE] = 1.0
    par[PAR_U] = 1.0
    q = np.zeros(6)
    p = np.array([0.25, 0.0, 0.0])
    joints = np.array([[1.0, 0.0, 0.1, 0.0, 1.0, 0.0]] + [[0.0, 0.0, 0.0, 0.05, 1.0, 0.0]] * 5)
    world = (joints,
             0.002, np.zeros(1, dtype=np.int64), np.zeros((1, clearance_kernels.CORE_SIZE)),
             np.zeros((1, clearance_kernels.FRAME_SIZE)), np.zeros((1, 3)),
             np.zeros((0, 9)), np.zeros((0, 4)), np.zeros((0, 6)),
             np.zeros((1, 6), dtype=np.int64))
    world[3][0, 0] = 1.0
    world[3][0, 8] = 1.0
    seq, tips = np.empty((8, 6)), np.empty((8, 3))
    tip_fk(chain, q[None], np.empty((1, 3)))
    tip_point(chain, q, np.empty(3))
    project_point(chain, lim, q, p, 6, np.empty(6))
    info = np.empty(7)
    scratch = (np.empty((8, 7, 3)), np.empty((8, 6)), np.empty((8, 6), dtype=np.uint8),
               np.empty(8), np.empty(8, dtype=np.int64))
    verify(chain, lim, par, q, q, q, *world, seq, tips, info, *scratch)
    try_point(chain, lim, par, q, p, 6, q, q, *world, seq, tips, info, *scratch)
    solver = solver_of(default_model())
    search_line(chain, lim, par, np.array([0.01, 0.005]), 1, q, q, 0.0, 1.0, p, True, False,
                *solver.fast_arguments(), *world, seq, tips, info, *scratch, seq.copy(),
                info.copy(), np.empty(5))


#: this module's warm-up (snake_kinematics.kernel_warm_up): started at import of
#: teleop_checks.py, waited for by a compiled Checker (TeleopCore)
WARM_UP = KernelWarmUp(_compile_all, 'snake-teleop-warm-up')

#: compile or load every entry (once per process; the seconds), the same on a thread, wait
warm_up, start_warm_up, wait_warm = WARM_UP.run, WARM_UP.start, WARM_UP.wait
