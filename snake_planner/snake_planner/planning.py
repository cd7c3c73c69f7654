"""
Collision-free cycloidal plans through tip via-points (no rclpy).

For every via-point the robot's whole IK family is sampled (branches, elbows, heights h of
the mid-point P_R4; snake_kinematics.geometric.family_samples_many, one compiled call for
all via-points), and candidates closer than the margin to an obstacle are dropped (one
batched clearance query for all via-points). One candidate per via-point is
then chosen for the path as a whole by dynamic programming over the via-points, minimising

    sum over segments of  T_seg + motion_weight * |dq / v_max|  +  clearance penalty

where T_seg is the segment's shortest limit-respecting cycloid duration (s) and the penalty
grows linearly from 0 (clearance >= margin + soft_clearance) to clearance_weight (at the
margin). Switching branch or elbows (the paper's re-computed phi) is just another edge.
Edges are checked lazily: the best path's segments are swept (CollisionWorld.sweep, proven
between samples); a colliding segment is removed and the DP re-run from that via-point. When
every edge into a via-point collides, an intermediate configuration is inserted: an IK
candidate of the tip mid-point between the two ends whose two sweeps are clear.
Times in s, lengths in m, angles in rad, configurations ordered as model.joint_names.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
import time

import numpy as np
from snake_description.kinematics import tip_position
from snake_kinematics.geometric import (family_samples, family_samples_many, solve,
                                        UnreachableError)

from . import compiled as C
from .collision import CollisionWorld, link_label, Sweep
from .report import StatusValues
from .timing import cycloid_durations, cycloid_trajectory, Trajectory, TWO_PI

REASONS = ('bad_request', 'start_in_collision', 'unreachable', 'blocked', 'no_transition')


class PlanningError(Exception):
    """
    No collision-free plan.

    reason: one of REASONS; via_index: the 0-based via-point where planning failed (-1 for the
    start); link: URDF link name ('' if none); obstacle: the obstacle's label ('' if none);
    best_clearance_m: the best clearance any candidate (or candidate motion) reached there (m, nan
    if not applicable).
    """

    def __init__(self, reason: str, message: str, via_index: int = -1, link: str = '',
                 obstacle: str = '', best_clearance_m: float = math.nan):
        super().__init__(message)
        if reason not in REASONS:
            raise ValueError(f'unknown planning failure reason {reason!r}')
        self.reason = reason
        self.via_index = int(via_index)
        self.link = link
        self.obstacle = obstacle
        self.best_clearance_m = float(best_clearance_m)


@dataclass(frozen=True)
class PlannerOptions:
    """
    Options of the planner.

    n_h: h samples per IK family member; insertion: held insertion (m), None = the start
    configuration's; soft_clearance (m) and clearance_weight (s): the clearance penalty;
    motion_weight (s): weight of |dq / v_max|; speed_scale: fraction of the velocity and
    acceleration limits the cycloids may use; bridge_attempts: colliding edges into one via-point
    tried with an intermediate configuration; max_rounds: lazy-DP rounds.
    """

    n_h: int = 12
    insertion: float | None = None
    soft_clearance: float = 0.01
    clearance_weight: float = 0.5
    motion_weight: float = 0.1
    speed_scale: float = 1.0
    bridge_attempts: int = 12
    max_rounds: int = 5000


@dataclass(frozen=True)
class PlanReport(StatusValues):
    """
    Summary of a plan: timing, search effort, clearance and dynamics.

    planning_time_s; n_via; n_intermediate (inserted configurations); candidates (IK
    candidates considered); sweeps (swept checks run); min_clearance_m over the whole
    motion (sampled, proven >= margin in between) and where: min_clearance_link,
    min_clearance_obstacle, min_clearance_segment (index of the piece); duration_s;
    peak_velocity_fraction, peak_acceleration_fraction (n,): peak |qd| / v_max and
    |qdd| / a_max per joint.
    """

    planning_time_s: float
    n_via: int
    n_intermediate: int
    candidates: int
    sweeps: int
    min_clearance_m: float
    min_clearance_link: str
    min_clearance_obstacle: str
    min_clearance_segment: int
    duration_s: float
    peak_velocity_fraction: np.ndarray
    peak_acceleration_fraction: np.ndarray


@dataclass(frozen=True)
class Plan:
    """
    A collision-free plan.

    trajectory; waypoints (m, n): the configurations it stops at (start first); via_index (n_via,):
    index into waypoints of each requested via-point; via_times (n_via,): when the trajectory
    reaches each via-point (s); report.
    """

    trajectory: Trajectory
    waypoints: np.ndarray
    via_index: np.ndarray
    via_times: np.ndarray
    report: PlanReport


@dataclass
class _Layer:
    q: np.ndarray            # (M, n) candidates
    penalty: np.ndarray      # (M,) clearance penalty (s)
    edges: np.ndarray = field(default=None)   # (M_prev, M) edge costs, inf where blocked


def edge_costs(Qa: np.ndarray, Qb: np.ndarray, v: np.ndarray, a: np.ndarray,
               motion_weight: float) -> np.ndarray:
    """
    Return the (Ma, Mb) segment costs: shortest cycloid duration + motion_weight * |dq / v| (s).

    One compiled call (compiled.edge_costs, the same arithmetic as `edge_costs_numpy`).
    """
    out = np.empty((Qa.shape[0], Qb.shape[0]))
    C.edge_costs(np.ascontiguousarray(Qa, dtype=float), np.ascontiguousarray(Qb, dtype=float),
                 np.ascontiguousarray(v, dtype=float), np.ascontiguousarray(a, dtype=float),
                 float(motion_weight), TWO_PI, out)
    return out


def edge_costs_numpy(Qa: np.ndarray, Qb: np.ndarray, v: np.ndarray, a: np.ndarray,
                     motion_weight: float) -> np.ndarray:
    """Return edge_costs by numpy over (Ma, Mb, n) arrays (the reference)."""
    dq = np.abs(Qb[None, :, :] - Qa[:, None, :])
    T = np.maximum(np.max(2.0 * dq / v, axis=2), np.sqrt(np.max(TWO_PI * dq / a, axis=2)))
    return T + motion_weight * np.linalg.norm(dq / v, axis=2)


class _Planner:

    def __init__(self, world: CollisionWorld, options: PlannerOptions):
        self.world = world
        self.model = world.model
        self.opt = options
        self.v = options.speed_scale * self.model.velocity_limit
        self.a = options.speed_scale * self.model.acceleration_limit
        self.sweeps = 0
        self.candidates = 0
        self._sweep_cache: dict[tuple, Sweep] = {}

    def label(self, obstacle: int) -> str:
        return self.world.obstacles[obstacle].label if obstacle >= 0 else ''

    def penalty(self, distance: np.ndarray) -> np.ndarray:
        soft = self.opt.soft_clearance
        short = np.clip((self.world.margin + soft - distance) / soft, 0.0, 1.0)
        return self.opt.clearance_weight * short

    def family(self, p: np.ndarray, insertion: float, k: int) -> np.ndarray:
        """IK candidates (M, n) of tip point p (via-point k); raises PlanningError."""
        try:
            Q = family_samples(self.model, p, insertion=insertion, n_h=self.opt.n_h).q
        except UnreachableError as e:
            raise PlanningError('bad_request' if e.reason in ('non_finite', 'bad_shape')
                                else 'unreachable', f'via-point {k}: {e}', k) from None
        if Q.shape[0] == 0:
            try:
                solve(self.model, p, insertion=insertion, refine=False)
            except UnreachableError as e:
                raise PlanningError('unreachable',
                                    f'via-point {k} {np.round(p, 6).tolist()} m: {e}', k) from None
            raise PlanningError('unreachable', f'via-point {k} {np.round(p, 6).tolist()} m has '
                                               f'no IK candidate at insertion {insertion} m', k)
        self.candidates += Q.shape[0]
        return Q

    def clear_candidates(self, P: np.ndarray,
                         insertion: float) -> list[tuple[np.ndarray, np.ndarray]]:
        """
        Return the clear IK candidates of every via-point.

        Per via-point, the candidates keeping the margin and their clearances (one batched
        clearance query for all); raises PlanningError('blocked') at the first blocked one.
        """
        try:
            samples, counts = family_samples_many(self.model, P, insertion=insertion,
                                                  n_h=self.opt.n_h)
        except UnreachableError:
            samples, counts = None, np.zeros(len(P), dtype=np.int64)
        if samples is None or not np.all(counts > 0):
            # one via-point at a time: the first without candidates raises its PlanningError
            families = [self.family(p, insertion, k) for k, p in enumerate(P)]
            Q_all = np.vstack(families)
            counts = np.array([Q.shape[0] for Q in families], dtype=np.int64)
        else:
            Q_all = samples.q
            self.candidates += Q_all.shape[0]
        res = self.world.clearance(Q_all, cap=self.world.margin + self.opt.soft_clearance,
                                   floor=self.world.margin)   # below the margin: dropped
        keep = res.distance >= self.world.margin
        ends = np.cumsum(counts)
        starts = ends - counts
        kept = np.add.reduceat(keep.astype(np.int64), starts)   # per via-point
        blocked = np.nonzero(kept == 0)[0]
        if blocked.size:
            k = int(blocked[0])
            Q = Q_all[starts[k]:ends[k]]
            exact = self.world.clearance(Q)   # exact again (below the floor: bounds)
            dist, link, obstacle = exact.distance, exact.link, exact.obstacle
            b = int(np.argmax(dist))
            raise PlanningError(
                'blocked', f'via-point {k} {np.round(P[k], 6).tolist()} m is blocked: the '
                f'best of {Q.shape[0]} IK candidates keeps {dist[b] * 1e3:.2f} mm between '
                f'{link_label(link[b])} and obstacle {self.label(obstacle[b])} (margin '
                f'{self.world.margin * 1e3:.2f} mm)',
                k, link_label(link[b]), self.label(obstacle[b]), dist[b])
        cut = np.cumsum(kept)[:-1]
        return list(zip(np.split(Q_all[keep], cut), np.split(res.distance[keep], cut)))

    def sweeps_of(self, motions) -> list[Sweep]:
        """
        Swept checks of (qa, qb) motions, cached; the uncached ones run as one batch.

        A motion's cache key is the bytes of its two ends rounded to 1e-12 (rad or m), all
        motions rounded in one call.
        """
        if not motions:
            return []
        A = np.round(np.array([a for a, _ in motions], dtype=float), 12)
        B = np.round(np.array([b for _, b in motions], dtype=float), 12)
        keys = [(a.tobytes(), b.tobytes()) for a, b in zip(A, B)]
        todo = [(k, m) for k, m in zip(keys, motions) if k not in self._sweep_cache]
        if todo:
            unique = dict(todo)
            results = self.world.sweep_many(list(unique.values()),
                                            cap=self.world.margin + self.opt.soft_clearance)
            self._sweep_cache.update(zip(unique.keys(), results))
            self.sweeps += len(unique)
        return [self._sweep_cache[k] for k in keys]

    def sweep(self, qa: np.ndarray, qb: np.ndarray) -> Sweep:
        return self.sweeps_of([(qa, qb)])[0]

    def bridge(self, qa: np.ndarray, qb: np.ndarray, p_b: np.ndarray, insertion: float):
        """
        Find a clear detour qa -> m -> qb through an IK candidate of the tip mid-point.

        (cost, mid configuration) of a clear detour qa -> m -> qb through an IK candidate of the
        tip mid-point, or None.
        """
        p_a = tip_position(self.model, qa)
        try:
            M = family_samples(self.model, 0.5 * (p_a + p_b), insertion=insertion,
                               n_h=self.opt.n_h).q
        except UnreachableError:
            return None
        if M.shape[0] == 0:
            return None
        res = self.world.clearance(M, cap=self.world.margin + self.opt.soft_clearance)
        clear = res.distance >= self.world.margin
        M, dist = M[clear], res.distance[clear]
        if M.shape[0] == 0:
            return None
        cost = (edge_costs(qa[None], M, self.v, self.a, self.opt.motion_weight)[0]
                + edge_costs(M, qb[None], self.v, self.a, self.opt.motion_weight)[:, 0]
                + self.penalty(dist))
        for j in np.argsort(cost)[:6]:
            if self.sweep(qa, M[j]).ok and self.sweep(M[j], qb).ok:
                return float(cost[j]), M[j].copy()
        return None


def plan(world: CollisionWorld, q_start: np.ndarray, via_points: np.ndarray,
         options: PlannerOptions = PlannerOptions()) -> Plan:
    """
    Return a collision-free plan from q_start through the tip via-points.

    q_start is (n,), the via-points (N, 3) in base_link (m).
    Raises PlanningError (reason, via-point, link, obstacle, best clearance) when none exists
    within the sampled IK family.
    """
    t_begin = time.perf_counter()
    model = world.model
    q_start = np.asarray(q_start, dtype=float).reshape(-1)
    P = np.asarray(via_points, dtype=float)
    if q_start.shape != (model.n_joints,) or not np.all(np.isfinite(q_start)):
        raise PlanningError('bad_request',
                            f'the start configuration must be {model.n_joints} finite values')
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] == 0:
        raise PlanningError('bad_request',
                            f'via-points must be a non-empty (N, 3) array, got shape {P.shape}')
    bad = np.nonzero(~np.all(np.isfinite(P), axis=1))[0]
    if bad.size:
        raise PlanningError('bad_request', f'via-point {bad[0]} has NaN or infinite coordinates',
                            int(bad[0]))
    if not model.within_limits(q_start, tol=1e-9):
        raise PlanningError(
            'bad_request',
            f'the start configuration {q_start.tolist()} is outside the joint limits')
    q_start = np.clip(q_start, model.lower, model.upper)
    planner = _Planner(world, options)
    start = world.clearance(q_start[None])
    if start.distance[0] < world.margin:
        raise PlanningError('start_in_collision',
                            f'the start configuration keeps only {start.distance[0] * 1e3:.2f} '
                            f'mm between {link_label(start.link[0])} and obstacle '
                            f'{planner.label(start.obstacle[0])} (margin '
                            f'{world.margin * 1e3:.2f} mm)', -1, link_label(start.link[0]),
                            planner.label(start.obstacle[0]), start.distance[0])
    insertion = q_start[0] if options.insertion is None else float(options.insertion)
    if not model.lower[0] <= insertion <= model.upper[0]:
        raise PlanningError('bad_request', f'insertion {insertion} m is outside its range '
                                           f'[{model.lower[0]}, {model.upper[0]}] m')
    layers = [_Layer(q_start[None].copy(), np.zeros(1))]
    candidates = planner.clear_candidates(P, insertion)
    penalties = np.split(planner.penalty(np.concatenate([d for _, d in candidates])),
                         np.cumsum([d.size for _, d in candidates])[:-1])   # one call for all
    for (Q, _), penalty in zip(candidates, penalties):
        layer = _Layer(Q, penalty)
        layer.edges = edge_costs(layers[-1].q, Q, planner.v, planner.a, options.motion_weight)
        layers.append(layer)
    path, bridges = _lazy_dp(planner, layers, P, insertion)
    waypoints, via_index = [q_start], []
    for k in range(1, len(layers)):
        mid = bridges.get((k, path[k - 1], path[k]))
        if mid is not None:
            waypoints.append(mid[1])
        waypoints.append(layers[k].q[path[k]])
        via_index.append(len(waypoints) - 1)
    W = np.array(waypoints)
    trajectory = cycloid_trajectory(model, W, options.speed_scale)
    reach = np.concatenate([[0.0], np.cumsum(cycloid_durations(W[1:] - W[:-1], planner.v,
                                                               planner.a))])
    report = _report(planner, trajectory, len(P), W.shape[0] - 1 - len(P),
                     time.perf_counter() - t_begin)
    return Plan(trajectory, W, np.array(via_index), reach[via_index], report)


def _lazy_dp(planner: _Planner, layers: list, P: np.ndarray, insertion: float):
    """
    Find the best path whose every edge sweeps clear, and its bridged edges.

    Best path (candidate index per layer) whose every edge sweeps clear, and the bridged edges
    {(layer, a, b): (cost, mid q)}.
    """
    n = len(layers)
    cost = [np.zeros(1)] + [None] * (n - 1)
    back = [None] * n
    verified: set = set()
    bridges: dict = {}
    tried: set = set()
    best_fail: dict = {}
    dirty = 1
    for _ in range(planner.opt.max_rounds):
        for k in range(dirty, n):
            total = cost[k - 1][:, None] + layers[k].edges
            total += layers[k].penalty   # in place: the same sum, one temporary fewer
            back[k] = total.argmin(axis=0)
            cost[k] = total[back[k], np.arange(total.shape[1])]
            if not np.isfinite(cost[k]).any():
                if _bridge_layer(planner, layers, k, cost[k - 1], P, insertion, bridges, tried):
                    break
                raise _no_transition(planner, k, best_fail.get(k), P)
        else:
            path = [0] * n
            path[-1] = int(np.argmin(cost[-1]))
            for k in range(n - 1, 0, -1):
                path[k - 1] = int(back[k][path[k]])
            first_bad = None
            edges = [(k, path[k - 1], path[k]) for k in range(1, n)]
            edges = [e for e in edges if e not in verified and e not in bridges]
            results = planner.sweeps_of([
                (layers[k - 1].q[a], layers[k].q[b]) for k, a, b in edges])
            for edge, s in zip(edges, results):
                k = edge[0]
                if s.ok:
                    verified.add(edge)
                    continue
                layers[k].edges[path[k - 1], path[k]] = np.inf
                prev = best_fail.get(k)
                if prev is None or s.distance > prev.distance:
                    best_fail[k] = s
                first_bad = k if first_bad is None else first_bad
            if first_bad is None:
                return path, bridges
            dirty = first_bad
            continue
        dirty = k
    raise PlanningError('no_transition',
                        f'no collision-free path found within {planner.opt.max_rounds} rounds')


def _bridge_layer(planner, layers, k, cost_prev, P, insertion, bridges, tried) -> bool:
    """Try intermediate configurations on the cheapest blocked edges into layer k."""
    layer = layers[k]
    base = edge_costs(layers[k - 1].q, layer.q, planner.v, planner.a, planner.opt.motion_weight)
    order = np.argsort((cost_prev[:, None] + base + layer.penalty[None, :]), axis=None)
    attempts = 0
    for flat in order:
        a, b = np.unravel_index(flat, base.shape)
        if not np.isfinite(cost_prev[a]) or (k, a, b) in tried:
            continue
        tried.add((k, a, b))
        found = planner.bridge(layers[k - 1].q[a], layer.q[b], P[k - 1], insertion)
        if found is not None:
            bridges[(k, int(a), int(b))] = found
            layer.edges[a, b] = found[0]
            return True
        attempts += 1
        if attempts >= planner.opt.bridge_attempts:
            return False
    return False


def _no_transition(planner, k, sweep, P) -> PlanningError:
    via = k - 1
    where = f'from the previous configuration to via-point {via} {np.round(P[via], 6).tolist()} m'
    if sweep is None:
        return PlanningError('no_transition', f'no collision-free motion {where}', via)
    link, obstacle = link_label(sweep.link), planner.label(sweep.obstacle)
    return PlanningError('no_transition',
                         f'no collision-free motion {where}: the best candidate motion comes '
                         f'within {sweep.distance * 1e3:.2f} mm ({link} to obstacle {obstacle}; '
                         f'margin {planner.world.margin * 1e3:.2f} mm)',
                         via, link, obstacle, sweep.distance)


def _report(planner: _Planner, trajectory: Trajectory, n_via: int, n_mid: int,
            elapsed: float) -> PlanReport:
    model = planner.model
    n = model.n_joints
    vel, acc = np.zeros(n), np.zeros(n)
    best = (math.inf, -1, -1, -1)
    pieces = trajectory.pieces
    sweeps = planner.sweeps_of([(p.q0, p.q0 + p.dq) for p in pieces])
    if pieces:   # the peaks over the pieces: the per-piece arithmetic, all pieces at once
        dq = np.abs(np.array([p.dq for p in pieces]))
        T = np.array([p.duration for p in pieces])[:, None]
        vel = np.maximum(vel, np.max(2.0 * dq / T / model.velocity_limit, axis=0))
        acc = np.maximum(acc, np.max(TWO_PI * dq / (T * T) / model.acceleration_limit, axis=0))
        i = int(np.argmin([s.distance for s in sweeps]))   # the first of the least
        if sweeps[i].distance < best[0]:
            best = (sweeps[i].distance, sweeps[i].link, sweeps[i].obstacle, i)
    return PlanReport(
        planning_time_s=elapsed, n_via=n_via, n_intermediate=n_mid, candidates=planner.candidates,
        sweeps=planner.sweeps, min_clearance_m=float(best[0]),
        min_clearance_link=link_label(best[1]) if best[1] >= 0 else '',
        min_clearance_obstacle=planner.label(best[2]), min_clearance_segment=int(best[3]),
        duration_s=trajectory.duration, peak_velocity_fraction=vel, peak_acceleration_fraction=acc)
