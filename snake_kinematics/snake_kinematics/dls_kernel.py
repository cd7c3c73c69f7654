"""
Clamped damped-least-squares (DLS) on the tip position, in scalar form for numba.

One source for both: numba compiles it (compiled.dls) and plain Python runs it as the
reference (jacobian._best_search, IkSolver(compiled=False)); the two give the same bits.
Standard DH forward kinematics (the paper's Eq. 1, as snake_description.kinematics), the
analytic position Jacobian (prismatic joint i: z_{i-1}; revolute: z_{i-1} x (p_tip -
o_{i-1})), and per step dq = J^T (J J^T + lambda^2 I)^-1 e with the joints at a limit that
the step pushes further out frozen (their columns removed) and the step recomputed, the
step capped at max_step (rad or m) and clamped into [lo, hi]. The 3x3 system is solved by
Gaussian elimination with partial pivoting (LAPACK's dgesv does the same, in another
order). Positions in m, angles in rad, base_link.
No rclpy.
"""
from __future__ import annotations

import math

from numba.extending import register_jitable
import numpy as np

__all__ = ['clamped_dls', 'tip_and_jacobian', 'DH_ROWS']

#: rows of the DH table clamped_dls takes: theta offset, d offset, a, alpha (rad, m, m, rad),
#: then 1.0 for a prismatic joint (q adds to d) and 0.0 for a revolute one (q adds to theta)
DH_ROWS = 5


def dh_table(model) -> np.ndarray:
    """Return the model's DH table (DH_ROWS, n) as clamped_dls takes it."""
    return np.array([model.dh_theta, model.dh_d, model.dh_a, model.dh_alpha,
                     np.asarray(model.is_prismatic, dtype=float)], dtype=float)


@register_jitable
def tip_and_jacobian(dh, q, tip, J):
    """
    Write the tip (3,) and the position Jacobian J (3, n) at q (n,) (m, m per m or rad).

    dh: dh_table(model). Frames are chained as ^0T_i = ^0T_{i-1} ^{i-1}T_i.
    """
    n = q.shape[0]
    R = np.eye(3)
    o = np.zeros(3)
    zs = np.empty((n, 3))
    os_ = np.empty((n, 3))
    for i in range(n):
        zs[i, 0], zs[i, 1], zs[i, 2] = R[0, 2], R[1, 2], R[2, 2]
        os_[i, 0], os_[i, 1], os_[i, 2] = o[0], o[1], o[2]
        prism = dh[4, i] != 0.0
        theta = dh[0, i] + (0.0 if prism else q[i])
        d = dh[1, i] + (q[i] if prism else 0.0)
        a, alpha = dh[2, i], dh[3, i]
        ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
        # A = [[ct, -st ca, st sa, a ct], [st, ct ca, -ct sa, a st], [0, sa, ca, d]]
        A = np.array([[ct, -st * ca, st * sa], [st, ct * ca, -ct * sa], [0.0, sa, ca]])
        p = np.array([a * ct, a * st, d])
        o_new = np.empty(3)
        for r in range(3):
            o_new[r] = R[r, 0] * p[0] + R[r, 1] * p[1] + R[r, 2] * p[2] + o[r]
        R_new = np.empty((3, 3))
        for r in range(3):
            for c in range(3):
                R_new[r, c] = R[r, 0] * A[0, c] + R[r, 1] * A[1, c] + R[r, 2] * A[2, c]
        R, o = R_new, o_new
    tip[0], tip[1], tip[2] = o[0], o[1], o[2]
    for i in range(n):
        if dh[4, i] != 0.0:
            J[0, i], J[1, i], J[2, i] = zs[i, 0], zs[i, 1], zs[i, 2]
        else:
            rx, ry, rz = o[0] - os_[i, 0], o[1] - os_[i, 1], o[2] - os_[i, 2]
            J[0, i] = zs[i, 1] * rz - zs[i, 2] * ry
            J[1, i] = zs[i, 2] * rx - zs[i, 0] * rz
            J[2, i] = zs[i, 0] * ry - zs[i, 1] * rx


@register_jitable
def _solve3(A, b, x):
    """Solve A x = b for a 3x3 A (copied), partial pivoting; x (3,)."""
    M = A.copy()
    v = b.copy()
    for k in range(3):
        p = k
        for r in range(k + 1, 3):
            if abs(M[r, k]) > abs(M[p, k]):
                p = r
        if p != k:
            for c in range(3):
                M[k, c], M[p, c] = M[p, c], M[k, c]
            v[k], v[p] = v[p], v[k]
        for r in range(k + 1, 3):
            f = M[r, k] / M[k, k]
            for c in range(k, 3):
                M[r, c] -= f * M[k, c]
            v[r] -= f * v[k]
    for k in range(2, -1, -1):
        s = v[k]
        for c in range(k + 1, 3):
            s -= M[k, c] * x[c]
        x[k] = s / M[k, k]


@register_jitable
def clamped_dls(dh, target, q0, lo, hi, iters, tol, damping, max_step, best_q):
    """
    Run clamped DLS from q0 inside [lo, hi]; write the best q seen into best_q, return its error.

    target (3,) m; q0, lo, hi, best_q (n,); iters steps at most; stops at an error <= tol
    (m) or when a step changes nothing. The damping is damping * min(1, error / 1 mm).
    """
    n = q0.shape[0]
    q = q0.copy()
    tip = np.empty(3)
    J = np.empty((3, n))
    e = np.empty(3)
    dq = np.zeros(n)
    y = np.empty(3)
    best_q[:] = q
    best_e = math.inf
    for _ in range(iters):
        tip_and_jacobian(dh, q, tip, J)
        for r in range(3):
            e[r] = target[r] - tip[r]
        err = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
        if err < best_e:
            best_q[:] = q
            best_e = err
        if err <= tol:
            break
        lam = damping * min(1.0, err / 1e-3)
        free = np.ones(n, dtype=np.bool_)
        for _k in range(n):
            A = np.zeros((3, 3))
            for r in range(3):
                A[r, r] = lam * lam
                for c in range(3):
                    for j in range(n):
                        if free[j]:
                            A[r, c] += J[r, j] * J[c, j]
            _solve3(A, e, y)
            for j in range(n):
                dq[j] = (J[0, j] * y[0] + J[1, j] * y[1] + J[2, j] * y[2]) if free[j] else 0.0
            pushed = False
            for j in range(n):
                out = (q[j] <= lo[j] and dq[j] < 0.0) or (q[j] >= hi[j] and dq[j] > 0.0)
                if free[j] and out:
                    free[j] = False
                    pushed = True
            if not pushed:
                break
        m = 0.0
        for j in range(n):
            m = max(m, abs(dq[j]))
        if m > max_step:
            for j in range(n):
                dq[j] *= max_step / m
        same = True
        for j in range(n):
            v = min(max(q[j] + dq[j], lo[j]), hi[j])
            if v != q[j]:
                same = False
            q[j] = v
        if same:
            break
    return best_e
