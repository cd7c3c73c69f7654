"""Vectorised batch IK (numpy): the same answers as geometric.solve, row by row."""
from __future__ import annotations

import numpy as np

from .geometric import BatchSolution, UnreachableError, solve


def solve_batch(model, targets, seeds=None, weights=None, insertion=None, refine=True) -> BatchSolution:
    try:
        P = np.asarray(targets, dtype=float)
    except (TypeError, ValueError):
        raise UnreachableError('bad_shape', 'targets must be an (N, 3) array of numbers') from None
    if P.ndim != 2 or P.shape[1] != 3:
        raise UnreachableError('bad_shape', f'targets must have shape (N, 3); got {P.shape}')
    n = P.shape[0]
    if seeds is None:
        S = [None] * n
    else:
        S = np.asarray(seeds, dtype=float)
        S = [S] * n if S.shape == (6,) else list(S)
        if len(S) != n:
            raise ValueError(f'{len(S)} seeds for {n} targets')
    q = np.full((n, 6), np.nan)
    branch = np.zeros(n, int)
    elbows = np.zeros((n, 2), int)
    h = np.full(n, np.nan)
    ins = np.full(n, np.nan)
    err = np.full(n, np.nan)
    method = np.full(n, '', dtype=object)
    ok = np.zeros(n, bool)
    errors = [None] * n
    for i in range(n):
        try:
            s = solve(model, P[i], seed=S[i], weights=weights, insertion=insertion, refine=refine)
        except UnreachableError as e:
            errors[i] = e
            continue
        q[i], branch[i], elbows[i], h[i], ins[i], err[i], method[i] = (
            s.q, s.branch, s.elbows, s.h, s.insertion, s.error_m, s.method)
        ok[i] = True
    return BatchSolution(q, branch, elbows, h, ins, err, method, ok, errors)
