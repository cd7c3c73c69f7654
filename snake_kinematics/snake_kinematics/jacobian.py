"""
The clamped damped-least-squares (DLS) searches: the fallback and the nearest reachable point.

The geometric family (family.py, policy.py) answers every reachable target exactly; DLS is used
only where no member of that family is inside the joint limits (the full self-motion
manifold of the 4R bend chain is two-dimensional, the paper's construction covers one
dimension of it), and to find the nearest reachable point of an unreachable target. Each
search from one start is dls_kernel.clamped_dls (the analytic position Jacobian, joint
clamping, a step cap), compiled (compiled.dls) or run as plain Python from the same source:
the two give the same bits. Positions in m, base_link. No rclpy.
"""
from __future__ import annotations

import numpy as np
from snake_description.kinematics import frame_poses

from . import compiled as C
from . import construction as K
from .chain import GeometricChain
from .dls_kernel import clamped_dls, dh_table

__all__ = ['dls_refine', 'nearest_reachable', 'fk_cloud']


def _best_search(model, chain, cloud, target, seed_q, insertion, n_random, iters, tol,
                 damping, max_step, compiled) -> tuple[np.ndarray, float]:
    """
    Run clamped DLS from every start (_starts) inside the limits; return the best (q, error m).

    Stops at the first search that reaches `tol` (m). insertion: held value, or None (free).
    compiled: compiled.dls, else dls_kernel.clamped_dls as plain Python (the reference).
    The arrays are passed as writable C-contiguous float64 copies: the one signature the
    warm-up compiles (compiled._compile_all), whatever the caller holds.
    """
    chain = chain if chain is not None else GeometricChain.of_model(model)
    target = np.array(target, dtype=float)
    lo, hi = np.array(model.lower, dtype=float), np.array(model.upper, dtype=float)
    if insertion is not None:
        lo[0] = hi[0] = float(insertion)
    dh = dh_table(model)
    run = C.dls if compiled else clamped_dls
    best = None
    for q0 in _starts(model, chain, cloud, target, np.asarray(seed_q, float), n_random):
        q = np.empty(model.n_joints)
        err = float(run(dh, target, np.clip(q0, lo, hi), lo, hi, int(iters), float(tol),
                        float(damping), float(max_step), q))
        if best is None or err < best[1]:
            best = (q, err)
        if err <= tol:
            break
    return best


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
               cloud=None, compiled: bool = True) -> tuple[np.ndarray, float] | None:
    """
    Find an in-limit q reaching `target` by clamped DLS, or None.

    An in-limit q reaching `target` within `tol` m by clamped DLS from several starts
    (see _starts), or None.
    insertion: held value (the insertion joint is then fixed), or None (free).
    chain, cloud: the model's GeometricChain and `fk_cloud` (built here if not given).
    compiled: run the searches compiled (compiled.dls) or as plain Python (_best_search).
    """
    q, err = _best_search(model, chain, cloud, target, seed_q, insertion, n_random, iters,
                          tol, damping, max_step, compiled)
    return (q, err) if err <= tol else None


def nearest_reachable(model, target, seed_q, insertion: float | None = None, iters: int = 200,
                      n_random: int = 16, chain: GeometricChain | None = None, cloud=None,
                      compiled: bool = True):
    """
    Return the in-limit (point, q) whose tip comes closest to `target`.

    (point (3,), q (6,)): the in-limit configuration (insertion held if given) whose tip
    comes closest to `target`, by clamped DLS from several starts (a local search from the
    nearest points of a 20 000-pose FK sample: the nearest found, not a certificate).
    chain, cloud, compiled: as in dls_refine.
    """
    q, _ = _best_search(model, chain, cloud, target, seed_q, insertion, n_random, iters, 0.0,
                        1e-3, 0.2, compiled)
    return frame_poses(model, q)[-1, :3, 3].copy(), q
