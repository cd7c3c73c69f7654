"""
Exact link-obstacle clearance, for whole batches of configurations (no rclpy).

Each link i (0-based, URDF `link_<i+1>`) is a capsule around the segment from the origin of
DH frame i to the origin of frame i+1, with the model's `link_radius`. Distances are in
metres, in base_link; negative values are penetration depths.

Narrow phase: coal (the maintained FCL fork pinocchio uses), pair by pair, never its
broadphase. python-fcl was measured to *overestimate* capsule-box distances by up to
6e-5 m (GJK early stop, the unsafe direction) and to be 2x slower per pair, so it is not used.

Cost structure (see bench/planner.py): forward kinematics for the whole batch (vectorised
numpy, 3x3 rotations and positions only), then a vectorised bound per (configuration, link,
obstacle) from each obstacle's core segment (Obstacle.core: a segment inside the solid and
a radius R whose capsule contains it):

    d(link segment, core) - R - r_link  <=  distance  <=  d(link segment, core) - r_link

Only the pairs whose lower bound can still be the configuration's minimum (or lies below
`cap`) need their exact distance; sphere pairs are exact from the bound itself. The result is
the exact minimum distance per configuration.

Two engines give those exact distances, with the same answers (checked against each other
in snake_planner/test/test_planner_compiled.py):

- the compiled fast path (compiled.py, the default): FK, the bounds and the exact distances
  of spheres, cylinders (where the bound is reached), boxes and convex meshes (where the
  link segment stays outside the solid) in one numba call per batch; only the pairs it
  cannot decide (a link segment entering a box or mesh, a cylinder's end region) go to coal;
- `CollisionWorld(..., compiled=False)`: numpy FK and bounds, coal for every open pair
  (the reference).

The stable API other packages use:

    clearance(model, Q, obstacles, cap=inf) -> Clearance(distance, link, obstacle)

and `CollisionWorld` (build once, query many times), whose `sweep(qa, qb)` proves that the
straight joint-space motion qa -> qb keeps the margin everywhere between its samples.
"""
from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import coal
import numpy as np
from snake_description.model import RobotModel
from snake_kinematics.kernel_warm_up import kernel_input

from . import compiled as C
from .obstacles import BOX, CYLINDER, MESH, Obstacle, SPHERE

C.start_warm_up()


class Clearance(NamedTuple):
    """
    Minimum link-obstacle distance per configuration, and where it occurs.

    Per configuration k: `distance[k]` (m), the minimum link-obstacle distance, exact when below
    the query's `cap` (otherwise a lower bound that is >= cap); `link[k]` the 0-based link index
    and `obstacle[k]` the index into the world's obstacles of that minimum. With no obstacles:
    distance +inf, link and obstacle -1.
    """

    distance: np.ndarray
    link: np.ndarray
    obstacle: np.ndarray


class Sweep(NamedTuple):
    """
    Result of a swept check qa -> qb.

    ok: the whole motion keeps distance >= margin (proven between samples).
    distance: the smallest clearance found at a sample (m; exact below the cap).
    s: the path parameter in [0, 1] of that sample (q = qa + s (qb - qa)).
    link, obstacle: where that minimum is (-1 without obstacles).
    samples: how many configurations were checked.
    """

    ok: bool
    distance: float
    s: float
    link: int
    obstacle: int
    samples: int


def coal_geometry(o: Obstacle):
    """Return the coal collision geometry of an obstacle, in its local frame."""
    if o.kind == SPHERE:
        return coal.Sphere(float(o.dims[0]))
    if o.kind == BOX:
        return coal.Box(*(float(v) for v in o.dims))
    if o.kind == CYLINDER:
        return coal.Cylinder(float(o.dims[0]), float(o.dims[1]))
    if o.kind == MESH:
        vertices = coal.StdVec_Vec3s()
        for v in o.vertices:
            vertices.append(np.array(v, dtype=float))
        triangles = coal.StdVec_Triangle()
        for f in o.faces:
            triangles.append(coal.Triangle(*(int(i) for i in f)))
        return coal.Convex(vertices, triangles)
    raise ValueError(f'unknown obstacle kind {o.kind!r}')


def z_to_axis_rotations(u: np.ndarray) -> np.ndarray:
    """Rotations (..., 3, 3) taking the z axis onto unit vectors u (..., 3) (Rodrigues)."""
    ux, uy, uz = u[..., 0], u[..., 1], u[..., 2]
    flip = uz < -1.0 + 1e-12
    k = 1.0 / np.where(flip, 1.0, 1.0 + uz)
    R = np.empty(u.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1.0 - k * ux * ux
    R[..., 0, 1] = -k * ux * uy
    R[..., 0, 2] = ux
    R[..., 1, 0] = -k * ux * uy
    R[..., 1, 1] = 1.0 - k * uy * uy
    R[..., 1, 2] = uy
    R[..., 2, 0] = -ux
    R[..., 2, 1] = -uy
    R[..., 2, 2] = uz
    if np.any(flip):
        R[flip] = np.diag([1.0, -1.0, -1.0])
    return R


def link_segments(model: RobotModel, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Start and end points (K, n, 3) in base_link (m) of every link for Q (K, n).

    Standard DH, frame i = frame i-1 * Rz(theta) Tz(d) Tx(a) Rx(alpha), carried as 3x3
    rotations and positions: the per-joint rotations and offsets of the whole batch are
    built at once, so the chain costs two small products per joint.
    """
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    K, n = Q.shape
    if n != model.n_joints:
        raise ValueError(f'configurations have {n} values; the robot has {model.n_joints} joints')
    prism = model.is_prismatic
    theta = np.where(prism, model.dh_theta, model.dh_theta + Q)
    d = np.where(prism, model.dh_d + Q, model.dh_d)
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(model.dh_alpha), np.sin(model.dh_alpha)
    M = np.empty((K, n, 3, 3))
    M[..., 0, 0], M[..., 0, 1], M[..., 0, 2] = ct, -st * ca, st * sa
    M[..., 1, 0], M[..., 1, 1], M[..., 1, 2] = st, ct * ca, -ct * sa
    M[..., 2, 0], M[..., 2, 1], M[..., 2, 2] = 0.0, sa, ca
    offset = np.stack([model.dh_a * ct, model.dh_a * st, d], axis=-1)[..., None]   # (K, n, 3, 1)
    pts = np.empty((K, n + 1, 3))
    pts[:, 0] = 0.0
    R = None
    for i in range(n):
        step = offset[:, i, :, 0] if R is None else (R @ offset[:, i])[..., 0]
        pts[:, i + 1] = pts[:, i] + step
        R = M[:, i] if R is None else R @ M[:, i]
    return pts[:, :-1], pts[:, 1:]


class CoreSegments:
    """
    Fixed segments with the constants their distance queries reuse.

    Fixed segments C->D (M, 3) (points allowed) with the constants their distance queries reuse.
    """

    def __init__(self, C: np.ndarray, D: np.ndarray):
        self.C = np.asarray(C, dtype=float).reshape(-1, 3)
        self.d2 = np.asarray(D, dtype=float).reshape(-1, 3) - self.C
        self.e = np.einsum('mj,mj->m', self.d2, self.d2)
        point = self.e <= 1e-30
        self.inv_e = np.where(point, 0.0, 1.0 / np.where(point, 1.0, self.e))
        self.point = point.astype(float)

    def distances(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """
        Return the distances from the segments A->B to the fixed segments.

        Distances (K, n, M) from the segments A->B (K, n, 3) (non-degenerate), by clamped closest
        points: s on A->B, t on C->D (a point gets t = -1 so that its branch projects onto A->B).
        """
        K, n, _ = A.shape
        A2, d1 = A.reshape(-1, 3), (B - A).reshape(-1, 3)
        r = A2[:, None, :] - self.C[None]
        a = np.einsum('lj,lj->l', d1, d1)[:, None]
        b = d1 @ self.d2.T
        c = np.einsum('lj,lmj->lm', d1, r)
        f = np.einsum('lmj,mj->lm', r, self.d2)
        denom = a * self.e - b * b
        lo, hi = 0.0, 1.0
        s = np.minimum(
            np.maximum((b * f - c * self.e) / np.where(denom > 1e-30 * a, denom, np.inf), lo), hi)
        t = (b * s + f) * self.inv_e - self.point
        s = np.where(t < lo, np.minimum(np.maximum(-c / a, lo), hi),
                     np.where(t > hi, np.minimum(np.maximum((b - c) / a, lo), hi), s))
        t = np.minimum(np.maximum(t, lo), hi)
        diff = r + s[..., None] * d1[:, None, :] - t[..., None] * self.d2[None]
        return np.sqrt(np.einsum('lmj,lmj->lm', diff, diff)).reshape(K, n, -1)


def segment_distances(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray) -> np.ndarray:
    """
    Return the distances between the segments A->B and the segments C->D.

    Distances (K, n, M) between the segments A->B (K, n, 3) (non-degenerate) and the segments C->D
    (M, 3) (possibly points).
    """
    return CoreSegments(C, D).distances(A, B)


class CollisionWorld:
    """
    The robot's link capsules against a fixed tuple of obstacles.

    margin: the clearance to keep (m), default the model's `clearance_margin`;
    link_radius: capsule radius (m), default the model's `link_radius`; compiled: the
    compiled fast path (True, the default; its kernel compiled or loaded before the first
    query) or the numpy + coal reference (False).
    """

    def __init__(self, model: RobotModel, obstacles: Sequence[Obstacle],
                 margin: float | None = None, link_radius: float | None = None,
                 compiled: bool = True):
        self.model = model
        self.compiled = bool(compiled)
        self.obstacles = tuple(obstacles)
        self.margin = float(model.clearance_margin if margin is None else margin)
        self.link_radius = float(model.link_radius if link_radius is None else link_radius)
        n = model.n_joints
        cores = [o.core() for o in self.obstacles]
        self._joints = tuple((bool(pr), float(th), float(d), float(a), math.cos(al), math.sin(al))
                             for pr, th, d, a, al in zip(model.is_prismatic, model.dh_theta,
                                                         model.dh_d, model.dh_a, model.dh_alpha))
        self._cores = CoreSegments(np.array([c[0] for c in cores], dtype=float).reshape(-1, 3),
                                   np.array([c[1] for c in cores], dtype=float).reshape(-1, 3))
        self._core_r = np.array([c[2] for c in cores], dtype=float)
        self._sphere = np.array([o.kind == SPHERE for o in self.obstacles], dtype=bool)
        self._geometries = [coal_geometry(o) for o in self.obstacles]
        self._poses = [coal.Transform3s(o.pose[:3, :3], o.pose[:3, 3]) for o in self.obstacles]
        self._caps: list[tuple | None] = [None] * n
        self._request = coal.DistanceRequest()
        self._request.gjk_tolerance = 1e-9
        self._result = coal.DistanceResult()
        self._link_pose = coal.Transform3s()
        self._sweep_weights = self._displacement_weights()
        #: per joint: moving it by dq moves no link point by more than |dq| times this (m)
        self.displacement_weights = self._sweep_weights
        self.kernel_arrays = self._kernel_arrays() if self.compiled else None
        if self.compiled:
            C.wait_warm()

    def _kernel_arrays(self) -> tuple:
        """Return the robot and obstacles as the compiled kernel's arguments (compiled.py)."""
        m = len(self.obstacles)
        kinds = np.array([{SPHERE: C.SPHERE_K, BOX: C.BOX_K, CYLINDER: C.CYLINDER_K,
                           MESH: C.MESH_K}[o.kind] for o in self.obstacles], dtype=np.int64)
        cs = self._cores
        core = np.zeros((m, C.CORE_SIZE))
        core[:, 0:3], core[:, 3:6], core[:, 6] = cs.C, cs.d2, cs.e
        core[:, 7], core[:, 8], core[:, 9] = cs.inv_e, cs.point, self._core_r
        frames = np.zeros((m, C.FRAME_SIZE))
        dims = np.zeros((m, 3))
        offs = np.zeros((m, 6), dtype=np.int64)
        tris, planes, edges = [], [], []
        for k, o in enumerate(self.obstacles):
            frames[k, :9] = o.pose[:3, :3].reshape(-1)
            frames[k, 9:] = o.pose[:3, 3]
            if o.kind == BOX:
                dims[k] = 0.5 * o.dims
            if o.kind != MESH:
                continue
            V = o.vertices @ o.pose[:3, :3].T + o.pose[:3, 3]
            centre = V.mean(axis=0)
            offs[k, 0], offs[k, 2], offs[k, 4] = len(tris), len(planes), len(edges)
            seen = set()
            for f in o.faces.tolist():
                a, b, c = V[f[0]], V[f[1]], V[f[2]]
                tris.append(np.concatenate([a, b, c]))
                normal = np.cross(b - a, c - a)
                normal /= np.linalg.norm(normal)
                if normal @ (centre - a) > 0:
                    normal = -normal
                planes.append(np.append(normal, normal @ a))
                for u, v in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
                    if (min(u, v), max(u, v)) not in seen:
                        seen.add((min(u, v), max(u, v)))
                        edges.append(np.concatenate([V[u], V[v]]))
            offs[k, 1], offs[k, 3], offs[k, 5] = len(tris), len(planes), len(edges)
        joints = np.array(self._joints, dtype=float).reshape(-1, 6)
        return (joints, self.link_radius, kinds, core, frames, dims,
                np.array(tris, dtype=float).reshape(-1, 9),
                np.array(planes, dtype=float).reshape(-1, 4),
                np.array(edges, dtype=float).reshape(-1, 6), offs)

    # --- clearance -------------------------------------------------------------------------

    def _segments_one(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """
        Compute link_segments for a single configuration in plain floats.

        link_segments for a single configuration in plain floats (numpy's per-call cost dominates
        at K = 1); (1, n, 3) arrays.
        """
        x0, x1, x2 = 1.0, 0.0, 0.0
        y0, y1, y2 = 0.0, 1.0, 0.0
        z0, z1, z2 = 0.0, 0.0, 1.0
        p0 = p1 = p2 = 0.0
        pts = [(0.0, 0.0, 0.0)]
        for (prism, th, d, a, ca, sa), v in zip(self._joints, q.tolist()):
            if prism:
                d += v
            else:
                th += v
            ct, st = math.cos(th), math.sin(th)
            u0, u1, u2 = ct * x0 + st * y0, ct * x1 + st * y1, ct * x2 + st * y2
            w0, w1, w2 = ct * y0 - st * x0, ct * y1 - st * x1, ct * y2 - st * x2
            p0, p1, p2 = p0 + d * z0 + a * u0, p1 + d * z1 + a * u1, p2 + d * z2 + a * u2
            x0, x1, x2 = u0, u1, u2
            y0, y1, y2, z0, z1, z2 = (ca * w0 + sa * z0, ca * w1 + sa * z1, ca * w2 + sa * z2,
                                      ca * z0 - sa * w0, ca * z1 - sa * w1, ca * z2 - sa * w2)
            pts.append((p0, p1, p2))
        P = np.array(pts)
        return P[None, :-1], P[None, 1:]

    def _distance_functors(self, i: int, length: float) -> list:
        """
        Return coal's distance functors of link i with every obstacle.

        coal's per-pair distance functors of link i (a capsule of `length` m) with every obstacle,
        rebuilt when the length changes (the prismatic joint's link).
        """
        cached = self._caps[i]
        if cached is None or abs(cached[0] - length) > 1e-12:
            capsule = coal.Capsule(self.link_radius, length)
            cached = (
                length, [coal.ComputeDistance(capsule, g) for g in self._geometries], capsule)
            self._caps[i] = cached
        return cached[1]

    def clearance(self, Q: np.ndarray, cap: float = np.inf, floor: float = -np.inf) -> Clearance:
        """
        Return the minimum link-obstacle distance of each configuration of Q (K, n).

        See Clearance. floor (m): the compiled path may report a distance below floor as an
        upper bound (a link inside a box or mesh as -link_radius, without coal's depth), for
        callers that only compare with a margin >= floor; -inf (the default): exact.
        """
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        K = Q.shape[0]
        if not self.obstacles:
            return Clearance(np.full(K, np.inf), np.full(K, -1), np.full(K, -1))
        if self.compiled:
            return self._clearance_compiled(Q, cap, floor)
        A, B = self._segments_one(Q[0]) if K == 1 else link_segments(self.model, Q)
        d = self._cores.distances(A, B)
        upper = d - self.link_radius
        lower = upper - self._core_r
        best_upper = np.where(self._sphere, lower, upper).reshape(K, -1).min(axis=1)
        threshold = np.minimum(best_upper, cap)
        exact = lower.copy()
        ks, links, obs = np.nonzero((lower <= threshold[:, None, None]) & ~self._sphere)
        if ks.size:
            exact[ks, links, obs] = self._coal_pairs(A, B, ks, links, obs)
        flat = exact.reshape(K, -1)
        arg = flat.argmin(axis=1)
        m = len(self.obstacles)
        return Clearance(flat[np.arange(K), arg], arg // m, arg % m)

    def _coal_pairs(self, A, B, ks, links, obs) -> list:
        """Return coal's signed distances (m) of the pairs (config ks, link, obstacle)."""
        seg = B[ks, links] - A[ks, links]
        length = np.linalg.norm(seg, axis=1)
        R = z_to_axis_rotations(seg / length[:, None])
        mid = 0.5 * (A[ks, links] + B[ks, links])
        request, result = self._request, self._result
        pose, poses = self._link_pose, self._poses
        values = []
        for i, o, L, Rj, mj in zip(links.tolist(), obs.tolist(), length.tolist(), R, mid):
            pose.setRotation(Rj)
            pose.setTranslation(mj)
            result.clear()
            values.append(self._distance_functors(i, L)[o](pose, poses[o], request, result))
        return values

    def _clearance_compiled(self, Q: np.ndarray, cap: float, floor: float) -> Clearance:
        """clearance() by the compiled fast path, coal for the pairs it leaves open."""
        K, n = Q.shape
        if n != self.model.n_joints:
            raise ValueError(f'configurations have {n} values; the robot has '
                             f'{self.model.n_joints} joints')
        m = len(self.obstacles)
        pts = np.empty((K, n + 1, 3))
        exact = np.empty((K, n * m))
        need = np.empty((K, n * m), dtype=np.uint8)
        dist = np.empty(K)
        arg = np.empty(K, dtype=np.int64)
        pending = C.clearance_rows(kernel_input(Q), *self.kernel_arrays, float(cap),
                                   float(floor), pts, exact, need, dist, arg)
        if pending:
            ks, j = np.nonzero(need)
            links, obs = j // m, j % m
            exact[ks, j] = self._coal_pairs(pts[:, :-1], pts[:, 1:], ks, links, obs)
            rows = np.unique(ks)
            arg[rows] = exact[rows].argmin(axis=1)
            dist[rows] = exact[rows, arg[rows]]
        return Clearance(dist, arg // m, arg % m)

    # --- swept motion ----------------------------------------------------------------------

    def _displacement_weights(self) -> np.ndarray:
        """
        Return the per-joint bounds on how far a joint move displaces any link point.

        w (n,) with: moving joint j by dq_j moves no point of any link by more than
        |dq_j| * w_j (m). Revolute: the reach of links j.. from the joint axis through frame j
        (bounded by the sum of their longest lengths); prismatic: 1.
        """
        m = self.model
        d_max = np.where(m.is_prismatic,
                         np.maximum(np.abs(m.dh_d + m.lower), np.abs(m.dh_d + m.upper)),
                         np.abs(m.dh_d))
        lengths = np.hypot(m.dh_a, d_max)
        reach = np.cumsum(lengths[::-1])[::-1]
        return np.where(m.is_prismatic, 1.0, reach)

    def displacement_bound(self, dq: np.ndarray) -> float:
        """
        Return the largest distance any link point can move for the joint move dq.

        Largest distance (m) any link point can move when the joints move by dq along a straight
        joint-space line.
        """
        return float(np.abs(np.asarray(dq, dtype=float)) @ self._sweep_weights)

    def sweep(self, qa: np.ndarray, qb: np.ndarray, cap: float = 0.03, resolution: float = 0.004,
              min_step: float = 1e-5) -> Sweep:
        """
        Check the straight joint-space motion q(s) = qa + s (qb - qa), s in [0, 1].

        Between samples s0 < s1 with clearances c0, c1, no point moves more than D (s1 - s0)
        where D = displacement_bound(qb - qa); so the clearance stays >= margin on [s0, s1]
        whenever c0 + c1 - 2 margin >= D (s1 - s0). Samples start `resolution` m of motion
        apart and intervals that fail the test are bisected (down to `min_step` m of motion)
        until proven or a sample violates the margin. `cap` limits exact distance queries to
        pairs closer than cap (m); the proof uses the lower bounds beyond it.
        """
        return self.sweep_many([(qa, qb)], cap, resolution, min_step)[0]

    def sweep_many(self, motions, cap: float = 0.03, resolution: float = 0.004,
                   min_step: float = 1e-5) -> list[Sweep]:
        """
        Run sweep() for several (qa, qb) motions at once.

        Every round of samples of all the motions goes to one batched clearance query. The
        first round (every motion's evenly spaced samples, numpy's linspace arithmetic) and
        its proof test run over all motions at once; only the motions that need bisection
        go on one by one.
        """
        cap = max(cap, self.margin + 2.0 * resolution)
        m = self.margin
        if not motions:
            return []
        QA = np.array([np.asarray(qa, dtype=float) for qa, _ in motions])
        DQ = np.array([np.asarray(qb, dtype=float) for _, qb in motions]) - QA
        D = np.array([self.displacement_bound(dq) for dq in DQ])   # as sweep() computes it
        num = np.array([max(1, math.ceil(d / resolution)) + 1 for d in D.tolist()])
        ends = np.cumsum(num)
        starts = ends - num
        which = np.repeat(np.arange(len(num)), num)
        # np.linspace(0, 1, num): j * (1 / (num - 1)), the last sample exactly 1
        s_all = (np.arange(ends[-1]) - starts[which]).astype(float) * (1.0 / (num - 1.0))[which]
        s_all[ends - 1] = 1.0
        first = self.clearance(QA[which] + s_all[:, None] * DQ[which], cap)
        c = first.distance
        ok = np.logical_and.reduceat(c >= m, starts)
        inside = which[:-1] == which[1:]   # consecutive samples of one motion
        failed = inside & (c[:-1] + c[1:] - 2.0 * m < D[which[:-1]] * (s_all[1:] - s_all[:-1]))
        bisect = ok & (np.add.reduceat(np.append(failed, False).astype(np.int64), starts) > 0)
        states = []
        for i in np.nonzero(bisect)[0].tolist():
            sl = slice(starts[i], ends[i])
            s, ci = s_all[sl], c[sl]
            states.append({'i': i, 'qa': QA[i], 'dq': DQ[i], 'D': float(D[i]), 's': [s],
                           'res': [Clearance(ci, first.link[sl], first.obstacle[sl])],
                           'ok': True, 'pending': (s[:-1], s[1:], ci[:-1], ci[1:])})
        while True:
            active, batch = [], []
            for st in states:
                if not st['ok'] or st['pending'] is None:
                    continue
                lo, hi, clo, chi = st['pending']
                failed = clo + chi - 2.0 * m < st['D'] * (hi - lo)
                if not np.any(failed):
                    st['pending'] = None
                    continue
                lo, hi, clo, chi = lo[failed], hi[failed], clo[failed], chi[failed]
                if st['D'] * (hi[0] - lo[0]) < min_step:
                    st['ok'], st['pending'] = False, None
                    continue
                mids = 0.5 * (lo + hi)
                st['pending'] = (lo, hi, clo, chi)
                st['s'].append(mids)
                active.append(st)
                batch.append(st['qa'] + mids[:, None] * st['dq'])
            if not active:
                break
            self._sweep_round(active, batch, cap)
            for st in active:
                lo, hi, clo, chi = st['pending']
                mids, cm = st['s'][-1], st['res'][-1].distance
                if np.any(cm < m):
                    st['ok'], st['pending'] = False, None
                else:
                    st['pending'] = (np.concatenate([lo, mids]), np.concatenate([mids, hi]),
                                     np.concatenate([clo, cm]), np.concatenate([cm, chi]))
        out = []
        for i in range(len(num)):
            a, b = starts[i], ends[i]
            k = a + int(np.argmin(c[a:b]))
            out.append(Sweep(bool(ok[i]), float(c[k]), float(s_all[k]), int(first.link[k]),
                             int(first.obstacle[k]), int(b - a)))
        for st in states:
            all_s = np.concatenate(st['s'])
            dist = np.concatenate([r.distance for r in st['res']])
            k = int(np.argmin(dist))
            link = int(np.concatenate([r.link for r in st['res']])[k])
            obstacle = int(np.concatenate([r.obstacle for r in st['res']])[k])
            out[st['i']] = Sweep(st['ok'], float(dist[k]), float(all_s[k]), link, obstacle,
                                 int(all_s.size))
        return out

    def _sweep_round(self, states, batch, cap) -> None:
        """One batched clearance query; each state's slice is appended to its 'res'."""
        res = self.clearance(np.vstack(batch), cap)
        start = 0
        for st, q in zip(states, batch):
            end = start + len(q)
            st['res'].append(Clearance(res.distance[start:end], res.link[start:end],
                                       res.obstacle[start:end]))
            start = end


_LAST_WORLD: list = []


def clearance(model: RobotModel, Q: np.ndarray, obstacles: Sequence[Obstacle],
              cap: float = np.inf) -> Clearance:
    """
    Return the minimum link-obstacle distance per configuration of Q.

    Minimum link-obstacle distance (m) per configuration of Q (K, n), with the link (0-based) and
    the obstacle (index into `obstacles`) where it occurs; see Clearance.

    Reuses the previous call's CollisionWorld while model and obstacles are the same
    objects (teleoperation calls this every cycle); build a CollisionWorld to hold one.
    """
    obstacles = tuple(obstacles)
    if _LAST_WORLD:
        world = _LAST_WORLD[0]
        if world.model is model and len(world.obstacles) == len(obstacles) and \
                all(a is b for a, b in zip(world.obstacles, obstacles)):
            return world.clearance(Q, cap)
    world = CollisionWorld(model, obstacles)
    _LAST_WORLD[:] = [world]
    return world.clearance(Q, cap)


def link_label(i: int) -> str:
    """Return the URDF name of 0-based link i."""
    return f'link_{i + 1}'
