"""
Analytic position Jacobian of the tip and a clamped DLS refinement.

Analytic position Jacobian of the tip and a damped-least-squares (DLS) refinement with
joint clamping and a step cap.

The geometric family (family.py, policy.py) answers every reachable target exactly; DLS is used
only where no member of that family is inside the joint limits (the full self-motion
manifold of the 4R bend chain is two-dimensional, the paper's construction covers one
dimension of it), and to find the nearest reachable point of an unreachable target.
No rclpy here.
"""
from __future__ import annotations

import math

import numpy as np
from snake_description.kinematics import frame_poses

from . import construction as K
from .chain import GeometricChain

__all__ = ['position_jacobian', 'dls_refine', 'nearest_reachable', 'dls_step', 'fk_cloud']


def position_jacobian(model, q) -> np.ndarray:
    """
    Return d tip / d q (3, 6) in base_link at q (6,) — or (..., 3, 6) for q (..., 6).

    Prismatic joint i: z_{i-1}; revolute joint i: z_{i-1} x (p_tip - o_{i-1}), with z_{i-1},
    o_{i-1} the axis and origin of DH frame i-1.
    """
    T = frame_poses(model, np.asarray(q, dtype=float))
    z = T[..., :-1, :3, 2]
    o = T[..., :-1, :3, 3]
    tip = T[..., -1, :3, 3]
    prism = np.asarray(model.is_prismatic)
    cols = np.where(prism[:, None], z, np.cross(z, tip[..., None, :] - o))
    return np.swapaxes(cols, -1, -2)


def dls_step(J: np.ndarray, e: np.ndarray, damping: float) -> np.ndarray:
    """Damped least squares dq = J^T (J J^T + lambda^2 I)^-1 e."""
    A = J @ J.T + (damping ** 2) * np.eye(J.shape[0])
    return J.T @ np.linalg.solve(A, e)


def _iterate(model, target, q, lo, hi, iters, tol, damping, max_step):
    """
    Run clamped DLS from q inside [lo, hi].

    DLS from q inside [lo, hi]: joints at a limit that the step would push further out are
    frozen (their Jacobian column removed) and the step recomputed; steps are capped at
    max_step (rad or m) and clamped into the limits. Returns the best (q, error) seen.
    """
    best_q, best_e = q.copy(), math.inf
    for _ in range(iters):
        T = frame_poses(model, q)
        e = target - T[-1, :3, 3]
        err = float(np.linalg.norm(e))
        if err < best_e:
            best_q, best_e = q.copy(), err
        if err <= tol:
            break
        J = position_jacobian(model, q)
        lam = damping * min(1.0, err / 1e-3)
        free = np.ones(q.size, bool)
        for _ in range(q.size):
            dq = dls_step(J * free, e, lam)
            push_out = (((q <= lo) & (dq < 0)) | ((q >= hi) & (dq > 0))) & free
            if not np.any(push_out):
                break
            free &= ~push_out
        n = float(np.max(np.abs(dq)))
        if n > max_step:
            dq *= max_step / n
        q_new = np.clip(q + dq, lo, hi)
        if np.array_equal(q_new, q):
            break
        q = q_new
    return best_q, best_e


def fk_cloud(model, n: int = 20_000) -> tuple[np.ndarray, np.ndarray]:
    """
    Return (Q, P): n in-limit configurations and their tips (m).

    (Q, P): n in-limit configurations (a fixed random draw) and their tips (m), the
    start pool of the DLS searches (an IkSolver builds it once, on first need).
    """
    rng = np.random.default_rng(20200386)
    Q = rng.uniform(model.lower, model.upper, size=(n, model.n_joints))
    return Q, frame_poses(model, Q)[:, -1, :3, 3]


def _starts(model, ch: GeometricChain, cloud, target, seed_q, n_random: int):
    """
    Return the start configurations of the DLS searches.

    Start configurations: the seed, the zero pose, limit-clipped family members and the
    n_random configurations of the FK cloud whose tips are nearest the target.
    """
    lo, hi = np.asarray(model.lower, float), np.asarray(model.upper, float)
    starts = [np.clip(seed_q, lo, hi), np.clip(np.zeros(model.n_joints), lo, hi)]
    # family members with the limits ignored, clipped into them: close to the target already
    cv = ch.vector
    x, y, z = (float(v) for v in target)
    for branch in (1, -1):
        ok, phi = K.phi_of(cv, x, y, branch, 0.0)
        if not ok:
            continue
        for d in (ch.d_lo, ch.d_hi):
            D, gamma, _, _ = K.chord(cv, x, y, z, branch, d)
            if D > ch.reach:
                continue
            hm = K.h_max(cv, D)
            for e1, e2 in K.ELBOWS:
                for h in (-0.9 * hm, 0.0, 0.9 * hm):
                    _, t1, t2, t3, t4 = K.angles(cv, D, gamma, e1, e2, h)
                    starts.append(np.clip(np.array(K.joint_values(cv, d, phi, t1, t2, t3, t4)),
                                          lo, hi))
    Q, P = cloud if cloud is not None else fk_cloud(model)
    near = np.argsort(np.linalg.norm(P - np.asarray(target, float), axis=1))[:n_random]
    starts += list(Q[near])
    return starts


def dls_refine(model, target, seed_q, insertion: float | None = None, tol: float = 1e-12,
               iters: int = 100, damping: float = 1e-3, max_step: float = 0.2,
               n_random: int = 12, chain: GeometricChain | None = None,
               cloud=None) -> tuple[np.ndarray, float] | None:
    """
    Find an in-limit q reaching `target` by clamped DLS, or None.

    An in-limit q reaching `target` within `tol` m by clamped DLS from several starts
    (see _starts), or None.
    insertion: held value (the insertion joint is then fixed), or None (free).
    chain, cloud: the model's GeometricChain and `fk_cloud` (built here if not given).
    """
    chain = chain if chain is not None else GeometricChain.of_model(model)
    target = np.asarray(target, dtype=float)
    lo, hi = np.asarray(model.lower, float).copy(), np.asarray(model.upper, float).copy()
    if insertion is not None:
        lo[0] = hi[0] = float(insertion)
    best = None
    for q0 in _starts(model, chain, cloud, target, np.asarray(seed_q, float), n_random):
        q, err = _iterate(model, target, np.clip(q0, lo, hi), lo, hi, iters, tol, damping,
                          max_step)
        if err <= tol:
            return q, err
        if best is None or err < best[1]:
            best = (q, err)
    return None


def nearest_reachable(model, target, seed_q, insertion: float | None = None, iters: int = 200,
                      n_random: int = 16, chain: GeometricChain | None = None, cloud=None):
    """
    Return the in-limit (point, q) whose tip comes closest to `target`.

    (point (3,), q (6,)): the in-limit configuration (insertion held if given) whose tip
    comes closest to `target`, by clamped DLS from several starts (a local search from the
    nearest points of a 20 000-pose FK sample: the nearest found, not a certificate).
    chain, cloud: as in dls_refine.
    """
    chain = chain if chain is not None else GeometricChain.of_model(model)
    target = np.asarray(target, dtype=float)
    lo, hi = np.asarray(model.lower, float).copy(), np.asarray(model.upper, float).copy()
    if insertion is not None:
        lo[0] = hi[0] = float(insertion)
    best = None
    for q0 in _starts(model, chain, cloud, target, np.asarray(seed_q, float), n_random):
        q, err = _iterate(model, target, np.clip(q0, lo, hi), lo, hi, iters, 0.0, 1e-3, 0.2)
        if best is None or err < best[1]:
            best = (q, err)
    q = best[0]
    return frame_poses(model, q)[-1, :3, 3].copy(), q
