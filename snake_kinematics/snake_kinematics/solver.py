"""
The IK solver object and the public API: one target, a batch, the family, one member.

`IkSolver(model)` holds everything precomputed for a model (as pinocchio's
`model.createData()` or ruckig's `Ruckig(dofs, dt)` do): the GeometricChain and its
kernel vector, the default weights, the insertion grid, the last caller's checked weights,
the DLS start cloud (built on first need) and the compiled kernels (compiled, or loaded
from the on-disk cache, when the solver is made). `IkSolver(model, compiled=False)` runs
the same kernels as plain Python and the numpy batch path: the reference the compiled
answers are tested against.

The module functions `solve(model, ...)`, `solve_batch(model, ...)`, `ik_family(model,
...)`, `configuration(model, ...)` are the convenience wrappers: they use `solver_of(model)`,
one IkSolver per model object (a small registry of the last few models).
Units SI; joint vectors ordered as `model.joint_names`; targets in base_link. No rclpy.
"""
from __future__ import annotations

from collections import OrderedDict
import math
import os
import threading
from typing import Callable, Sequence

import numpy as np

from . import compiled as C
from . import construction as K
from .batch import batch_inputs, batch_weights, fill_row, solve_batch_numpy
from .chain import check_insertion, check_target, default_weights, GeometricChain, insertion_grid
from .errors import UnreachableError
from .family import build_family, FamilySamples, IkFamily, member_configuration
from .intervals import family_rows
from .jacobian import dls_refine, fk_cloud
from .kernel_warm_up import kernel_input
from .policy import best_member
from .solution import BatchSolution, IkSolution
from .unreachable import classify_unreachable, min_chord, nearest_outside

C.start_warm_up()

__all__ = ['IkSolver', 'solver_of', 'solve', 'solve_batch',
           'ik_family', 'family_samples', 'family_samples_many', 'configuration']


NAN = math.nan
F64 = np.dtype(np.float64)
FOUND = C.FOUND


def _kernel_array(a) -> bool:
    """
    Tell whether `a` is an array compiled.solve_fast was compiled for (1-D float64, writable).

    Anything else would make numba search its signatures and raise TypeError, which costs
    about a millisecond; those arguments take the general path instead.
    """
    return type(a) is np.ndarray and a.dtype is F64 and a.ndim == 1 and a.flags.writeable


#: Rows per thread below which solve_batch runs on the calling thread only.
PARALLEL_MIN_ROWS = 2048
#: Rows per chunk of a threaded solve_batch (at most; at least PARALLEL_MIN_ROWS / 2): the
#: threads take chunks as they finish, so a thread that is preempted delays only its chunk.
PARALLEL_CHUNK = 4096


def run_chunks(fn, n: int, chunk: int, threads: int) -> None:
    """
    Call fn(a, b) for consecutive row ranges [a, b) of [0, n) on `threads` threads.

    The calling thread is one of them; each thread takes the next range when it is done
    with its last one. fn must release the GIL to run in parallel (the compiled kernels do).
    The first exception a thread raises is raised here after every thread has stopped.
    """
    starts = iter(range(0, n, chunk))
    lock = threading.Lock()
    errors: list[BaseException] = []

    def work():
        while not errors:
            with lock:
                a = next(starts, None)
            if a is None:
                return
            try:
                fn(a, min(n, a + chunk))
            except BaseException as e:   # re-raised on the calling thread below
                errors.append(e)

    workers = [threading.Thread(target=work, name='snake-ik-batch', daemon=True)
               for _ in range(threads - 1)]
    for t in workers:
        t.start()
    work()
    for t in workers:
        t.join()
    if errors:
        raise errors[0]


class IkSolver:
    """
    The geometric IK of one RobotModel with its precomputed state (see the module doc).

    compiled: run the numba kernels (True, the default) or the plain-Python / numpy
    reference (False). threads: threads of solve_batch, the calling one included (default:
    the CPU count).
    warm_up_s: seconds the process spent compiling or loading the kernels (compiled.py).
    """

    def __init__(self, model, compiled: bool = True, threads: int | None = None):
        self.model = model
        self.chain = GeometricChain.of_model(model)
        self.compiled = bool(compiled)
        self.threads = max(1, int(threads or os.cpu_count() or 1))
        self.default_weights = tuple(float(v) for v in default_weights(model))
        self.grid = insertion_grid(self.chain)
        self._cv = np.array(self.chain.vector)
        self._w = np.array(self.default_weights)
        self._grid = np.array(self.grid)
        self._home = np.array(self.chain.home)
        self._checked = (None, None, None)   # (a caller's weights tuple, checked tuple, array)
        self._cloud = None
        self.warm_up_s = C.wait_warm() if self.compiled else 0.0

    def fast_arguments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Return (cv, grid, w): compiled.solve_fast's arrays for this solver's default path.

        solve(target, seed) with float64 (3,) / (6,) arrays and no weights, score or
        insertion is `compiled.solve_fast(cv, grid, w, target, seed, nan, q)` when that
        returns FOUND (q then the answer); for callers inside other kernels. Read-only.
        """
        return self._cv, self._grid, self._w

    # -------------------------------------------------------------- inputs

    def cloud(self):
        """Return the DLS start pool (jacobian.fk_cloud), built on first need."""
        if self._cloud is None:
            self._cloud = fk_cloud(self.model)
        return self._cloud

    def _seed(self, seed):
        """Return the seed as a C-contiguous float64 (6,) array (the zero pose clipped if None)."""
        if seed is None:
            return self._home
        if isinstance(seed, np.ndarray) and seed.shape == (6,) and seed.dtype == np.float64:
            if not all(map(math.isfinite, seed.tolist())):
                raise ValueError(f'seed must be 6 finite joint values ordered as the model; '
                                 f'got {seed!r}')
            return seed if seed.flags.c_contiguous else seed.copy()
        try:
            s = np.array(seed, dtype=float)
        except (TypeError, ValueError):
            s = None
        if s is None or s.shape != (6,) or not np.all(np.isfinite(s)):
            raise ValueError(f'seed must be 6 finite joint values ordered as the model; '
                             f'got {seed!r}')
        return s

    def _weights(self, weights):
        """(tuple, array) of checked weights (the defaults if None)."""
        if weights is None:
            return self.default_weights, self._w
        checked = self._checked
        if weights is checked[0]:   # the same tuple as last time (a node's parameter)
            return checked[1], checked[2]
        if type(weights) in (tuple, list) and len(weights) == 6 and all(
                type(v) in (float, int) and math.isfinite(v) and v >= 0 for v in weights):
            w = tuple(float(v) for v in weights)
        else:
            try:
                wa = np.asarray(weights, dtype=float)
            except (TypeError, ValueError):
                wa = None
            if wa is None or wa.shape != (6,) or not np.all(np.isfinite(wa)) or np.any(wa < 0):
                raise ValueError(f'weights must be 6 non-negative numbers; got {weights!r}')
            w = tuple(float(v) for v in wa)
        wa = np.array(w)
        if type(weights) is tuple:
            self._checked = (weights, w, wa)
        return w, wa

    # -------------------------------------------------------------- one target

    def _best(self, x, y, z, sq, w, wa, held):
        """(cost, branch, e1, e2, h, q tuple, error) of the policy's member, or None."""
        if self.compiled:
            out = C.solve_one(self._cv, x, y, z, sq, wa, held is not None,
                              0.0 if held is None else held, self._grid)
            v = out.tolist()
            if v[C.OUT_FOUND] != C.FOUND:
                return None
            return (v[C.OUT_COST], int(v[C.OUT_BRANCH]), int(v[C.OUT_E1]), int(v[C.OUT_E2]),
                    v[C.OUT_H], tuple(v[C.OUT_Q:C.OUT_Q + 6]), v[C.OUT_ERR])
        cv = self.chain.vector
        r = best_member(cv, x, y, z, tuple(sq.tolist()), w, held is not None,
                        0.0 if held is None else held, self.grid)
        if not r[0]:
            return None
        _, c, branch, e1, e2, d, h, phi, t1, t2, t3, t4 = r
        q = K.joint_values(cv, d, phi, t1, t2, t3, t4)
        return c, branch, e1, e2, h, q, K.tip_error(cv, *q, x, y, z)

    def solve(self, target, seed=None, weights=None, score: Callable | None = None,
              insertion: float | None = None, score_weight: float = 1.0, n_h: int = 32,
              refine: bool = True) -> IkSolution:
        """
        Solve one target (3,) in base_link (m).

        seed: (6,) configuration to stay close to (default: the zero pose clipped to the
            limits).
        weights: (6,) w in the distance sum_k w_k (q_k - seed_k)^2 (default
            `default_weights`: 1/v_max^2, i.e. squared seconds at full speed).
        insertion: None = free inside its range: the seed's insertion (clipped) is kept when
            a family member is admissible there, else the insertion grid is searched; a
            float = held there.
        score: optional hook score(Q (K, 6)) -> (K,), lower is better (e.g. negative obstacle
            clearance). With it the answer is the row of the sampled family (`n_h` samples
            per member at every insertion of the family, plus the distance-optimal one)
            minimising distance + score_weight * score; rows scored inf or nan are rejected.
        refine: allow the damped-least-squares fallback where no family member is in limits.

        Default policy (no score): policy.best_member, the admissible member and h
        minimising the weighted distance to the seed.
        Raises UnreachableError (reason, distance to the workspace, nearest reachable point).
        """
        if score is None and self.compiled and _kernel_array(target) and (
                seed is None or _kernel_array(seed)):
            # one compiled call: checks, policy, q; anything unusual takes the general path
            q = np.empty(6)
            r = C.solve_fast(self._cv, self._grid,
                             self._w if weights is None else self._weights(weights)[1],
                             target, self._home if seed is None else seed,
                             NAN if insertion is None else check_insertion(self.chain, insertion),
                             q)
            if r[0] == FOUND:
                return IkSolution(q, r[1], (r[2], r[3]), r[4], r[5], r[6], 'geometric', r[7])
        x, y, z = check_target(target)
        held = check_insertion(self.chain, insertion)
        sq = self._seed(seed)
        w, wa = self._weights(weights)
        best = self._best(x, y, z, sq, w, wa, held)
        if score is not None:
            return self._solve_scored(x, y, z, sq, w, held, score, score_weight, n_h, best)
        if best is None:
            return self._fallback(x, y, z, sq.copy(), w, held, refine)
        c, branch, e1, e2, h, q, err = best
        return IkSolution(np.array(q), branch, (e1, e2), h, q[0], err, 'geometric', c)

    def _solve_scored(self, x, y, z, sq, w, held, score, score_weight, n_h, best) -> IkSolution:
        fam = self.family((x, y, z), insertion=held)
        samples = fam.configurations(n_h)
        Q = samples.q
        meta = [(int(samples.branch[i]), (int(samples.elbows[i, 0]), int(samples.elbows[i, 1])),
                 float(samples.h[i]), float(samples.insertion[i])) for i in range(Q.shape[0])]
        if best is not None:
            c, branch, e1, e2, h, q, _ = best
            Q = np.vstack([Q, np.array(q)[None, :]])
            meta.append((branch, (e1, e2), h, q[0]))
        if Q.shape[0] == 0:
            return self._fallback(x, y, z, sq.copy(), w, held, True)
        dist = (np.asarray(w) * (Q - sq) ** 2).sum(axis=1)
        sc = np.asarray(score(Q), dtype=float).reshape(-1)
        if sc.shape != (Q.shape[0],):
            raise ValueError(f'score returned shape {sc.shape}; expected ({Q.shape[0]},)')
        total = dist + score_weight * np.where(np.isfinite(sc), sc, np.inf)
        k = int(np.argmin(total))
        if not np.isfinite(total[k]):
            raise UnreachableError('joint_limits', 'every family member was rejected by the score '
                                   'hook', 0.0, np.array([x, y, z]), Q[k])
        branch, elbows, h, d = meta[k]
        q = Q[k].copy()
        err = K.tip_error(self.chain.vector, *q.tolist(), x, y, z)
        return IkSolution(q, branch, elbows, h, d, err, 'geometric', float(total[k]))

    def _fallback(self, x, y, z, seed_q, w, held, refine) -> IkSolution:
        """
        No admissible family member: damped least squares inside the limits, else raise.

        A DLS answer has h = nan; its branch and elbows are read off the configuration (the plane
        angle's side of the target, the signs of bend_2 and bend_4; 0 when straight).
        """
        ch = self.chain
        if min_chord(ch, x, y, z, held) > ch.reach:
            raise classify_unreachable(self.model, ch, x, y, z, seed_q, held,
                                       compiled=self.compiled)
        if refine:
            res = dls_refine(self.model, np.array([x, y, z]), seed_q, insertion=held, chain=ch,
                             cloud=self.cloud(), compiled=self.compiled)
            if res is not None:
                q, err = res
                phi = q[1] + ch.off[0]
                branch = 1 if math.cos(phi) * x + math.sin(phi) * y >= 0 else -1
                t2, t4 = q[3] + ch.off[2], q[5] + ch.off[4]
                elbows = (-int(np.sign(t2)), -int(np.sign(t4)))
                return IkSolution(q, branch, elbows, math.nan, float(q[0]), err, 'dls',
                                  float((np.asarray(w) * (q - seed_q) ** 2).sum()))
        raise classify_unreachable(self.model, ch, x, y, z, seed_q, held, cloud=self.cloud(),
                                   compiled=self.compiled)

    # -------------------------------------------------------------- many targets

    def solve_batch(self, targets, seeds=None, weights=None, insertion: float | None = None,
                    refine: bool = True) -> BatchSolution:
        """
        solve() for N targets (N, 3): row i equals solve(targets[i], seed=seeds[i]).

        seeds: None (the default seed for every row), one (6,) seed for all rows, or (N, 6).
        Failed rows have ok False, nan q and their UnreachableError in `errors`; a target
        array that is not (N, 3) raises UnreachableError('bad_shape'). The compiled path
        runs compiled.solve_rows on chunks of rows from `threads` threads (run_chunks).
        """
        if not self.compiled:
            return solve_batch_numpy(self, targets, seeds, weights, insertion, refine)
        P, S, n = batch_inputs(self.chain, targets, seeds)
        held = check_insertion(self.chain, insertion)
        w, wa = batch_weights(self, weights)
        # a broadcast seed of 0 or 1 row is a read-only view: kernel_input copies it
        P, S = kernel_input(P), kernel_input(S)
        out = np.empty((n, C.ROW))
        args = (self._cv, wa, held is not None, 0.0 if held is None else held, self._grid)
        threads = min(self.threads, n // PARALLEL_MIN_ROWS)
        if threads <= 1:
            C.solve_rows(self._cv, P, S, wa, args[2], args[3], args[4], out)
        else:
            chunk = max(PARALLEL_MIN_ROWS // 2, min(PARALLEL_CHUNK, -(-n // (4 * threads))))
            run_chunks(lambda a, b: C.solve_rows(self._cv, P[a:b], S[a:b], wa, args[2], args[3],
                                                 args[4], out[a:b]), n, chunk, threads)
        found = out[:, C.OUT_FOUND] == C.FOUND
        res = BatchSolution(np.where(found[:, None], out[:, C.OUT_Q:C.OUT_Q + 6], np.nan),
                            np.where(found, out[:, C.OUT_BRANCH], 0).astype(int),
                            np.where(found[:, None], out[:, C.OUT_E1:C.OUT_E2 + 1], 0).astype(int),
                            np.where(found, out[:, C.OUT_H], np.nan),
                            np.where(found, out[:, C.OUT_Q], np.nan),
                            np.where(found, out[:, C.OUT_ERR], np.nan),
                            np.where(found, 'geometric', ''), found.copy(),
                            [None] * n)
        for i in np.nonzero(~found)[0].tolist():
            fill_row(self, res, i, P[i], None if seeds is None else S[i], weights, insertion,
                     refine)
        return res

    # -------------------------------------------------------------- the family

    def family(self, target, insertion: float | None = None, n_insertion: int = 5) -> IkFamily:
        """
        Return the admissible family for `target` (3,) in base_link (m).

        Each member is (branch +1/-1, elbows (e1, e2) in {+1, -1}^2, insertion (m)) with the
        closed h-intervals (m) on which every joint is inside its limits, found from
        closed-form limit crossings (intervals.py). insertion: a float holds the insertion
        joint there; None builds the family at `n_insertion` equally spaced insertion values
        over its range. Members without any admissible h are left out, so an empty family
        means no member of the construction is inside the limits at those insertions.
        Raises UnreachableError('bad_shape' / 'non_finite') for a bad target.
        """
        grid = self.grid if n_insertion == 5 else insertion_grid(self.chain, n_insertion)
        if self.compiled:
            cv = self._cv

            def rows(x, y, z, ds):
                return C.family_arrays(cv, x, y, z, np.array(ds, dtype=float))
        else:
            cv = self.chain.vector

            def rows(x, y, z, ds):
                return family_rows(cv, x, y, z, ds)
        return build_family(self.model, self.chain, target, insertion, grid, rows)

    def family_samples(self, target, insertion: float | None = None, n_h: int = 16,
                       n_insertion: int = 5) -> FamilySamples:
        """
        Return family(target, insertion, n_insertion).configurations(n_h), in one call.

        The compiled solver samples inside one compiled call (compiled.family_samples: the
        same counts per interval and numpy's linspace arithmetic; configurations equal the
        numpy sampling to a few ulps); the reference builds the IkFamily and samples it.
        Raises UnreachableError('bad_shape' / 'non_finite') for a bad target.
        """
        if not self.compiled:
            return self.family(target, insertion, n_insertion).configurations(n_h)
        x, y, z = check_target(target)
        held = check_insertion(self.chain, insertion)
        grid = self.grid if n_insertion == 5 else insertion_grid(self.chain, n_insertion)
        ds = np.array((held,) if held is not None else grid, dtype=float)
        q, meta = C.family_samples(self._cv, x, y, z, ds, int(n_h))
        ints = meta[:, [0, 1, 2, 5]].astype(int)
        return FamilySamples(q, ints[:, 0], ints[:, 1:3], meta[:, 3], meta[:, 4], ints[:, 3])

    def family_samples_many(self, targets, insertion: float | None = None, n_h: int = 16,
                            n_insertion: int = 5) -> tuple[FamilySamples, np.ndarray]:
        """
        Return family_samples of every row of targets (N, 3) (m, base_link), in one call.

        (samples, counts (N,)): the rows' FamilySamples one after the other, row i's counts[i]
        of them, each equal to family_samples(targets[i], insertion, n_h, n_insertion)
        (compiled: compiled.family_samples_many, the same kernel per row). Raises
        UnreachableError('bad_shape' / 'non_finite') for a bad target array or row.
        """
        try:
            P = np.asarray(targets, dtype=float)
        except (TypeError, ValueError):
            raise UnreachableError('bad_shape',
                                   'targets must be an (N, 3) array of numbers') from None
        if P.ndim != 2 or P.shape[1] != 3:
            raise UnreachableError('bad_shape', f'targets must have shape (N, 3); got {P.shape}')
        bad = np.nonzero(~np.all(np.isfinite(P), axis=1))[0]
        if bad.size:
            check_target(P[bad[0]])   # raises non_finite
        if not self.compiled:
            parts = [self.family_samples(p, insertion, n_h, n_insertion) for p in P]
            counts = np.array([len(s.q) for s in parts], dtype=np.int64)
            if not parts:
                return FamilySamples(np.empty((0, 6)), np.empty(0, int), np.empty((0, 2), int),
                                     np.empty(0), np.empty(0), np.empty(0, int)), counts
            return FamilySamples(*(np.concatenate(f) for f in zip(*parts))), counts
        held = check_insertion(self.chain, insertion)
        grid = self.grid if n_insertion == 5 else insertion_grid(self.chain, n_insertion)
        ds = np.array((held,) if held is not None else grid, dtype=float)
        q, meta, counts = C.family_samples_many(self._cv, kernel_input(P), ds, int(n_h))
        ints = meta[:, [0, 1, 2, 5]].astype(int)
        samples = FamilySamples(q, ints[:, 0], ints[:, 1:3], meta[:, 3], meta[:, 4], ints[:, 3])
        return samples, counts

    def configuration(self, target, branch: int, elbows: Sequence[int], h: float,
                      insertion: float) -> np.ndarray:
        """
        Return q (6,) of one member at height h (m), limits not checked.

        q (6,) of one member at height h (m): exact for the target, NOT checked against
        the bend limits (use `model.within_limits(q)` or pick h inside the member's
        intervals). Raises UnreachableError('out_of_reach') if the chord is longer than 4L
        or |h| exceeds sqrt(4L^2 - D^2/4), ValueError for a bad branch, elbow or insertion.
        """
        return member_configuration(self.chain, target, branch, elbows, h, insertion,
                                    nearest_outside)


# ------------------------------------------------------------------ convenience wrappers

_SOLVERS: OrderedDict = OrderedDict()
_SOLVERS_MAX = 8
_SOLVERS_LOCK = threading.Lock()


def solver_of(model) -> IkSolver:
    """
    Return the IkSolver the module functions use for `model`.

    The IkSolver the module functions use for `model` (made on first use, then kept
    for the last few model objects).
    """
    key = id(model)
    hit = _SOLVERS.get(key)
    if hit is not None and hit[0] is model:
        return hit[1]
    with _SOLVERS_LOCK:
        hit = _SOLVERS.get(key)
        if hit is not None and hit[0] is model:
            return hit[1]
        solver = IkSolver(model)
        _SOLVERS[key] = (model, solver)
        while len(_SOLVERS) > _SOLVERS_MAX:
            _SOLVERS.popitem(last=False)
        return solver


def solve(model, target, seed=None, weights=None, score: Callable | None = None,
          insertion: float | None = None, score_weight: float = 1.0, n_h: int = 32,
          refine: bool = True) -> IkSolution:
    """`IkSolver.solve` on solver_of(model)."""
    return solver_of(model).solve(target, seed, weights, score, insertion, score_weight, n_h,
                                  refine)


def solve_batch(model, targets, seeds=None, weights=None, insertion: float | None = None,
                refine: bool = True) -> BatchSolution:
    """`IkSolver.solve_batch` on solver_of(model)."""
    return solver_of(model).solve_batch(targets, seeds, weights, insertion, refine)


def ik_family(model, target, insertion: float | None = None, n_insertion: int = 5) -> IkFamily:
    """`IkSolver.family` on solver_of(model)."""
    return solver_of(model).family(target, insertion, n_insertion)


def family_samples_many(model, targets, insertion: float | None = None, n_h: int = 16,
                        n_insertion: int = 5) -> tuple[FamilySamples, np.ndarray]:
    """`IkSolver.family_samples_many` on solver_of(model)."""
    return solver_of(model).family_samples_many(targets, insertion, n_h, n_insertion)


def family_samples(model, target, insertion: float | None = None, n_h: int = 16,
                   n_insertion: int = 5) -> FamilySamples:
    """`IkSolver.family_samples` on solver_of(model)."""
    return solver_of(model).family_samples(target, insertion, n_h, n_insertion)


def configuration(model, target, branch: int, elbows: Sequence[int], h: float,
                  insertion: float) -> np.ndarray:
    """
    Return q (6,) of one member at height h (m), limits not checked.

    `IkSolver.configuration` on solver_of(model).
    """
    return solver_of(model).configuration(target, branch, elbows, h, insertion)
