"""
An independent safety checker for joint-space samples (tests and bench/safety_invariants.py).

It shares no code with the planner, teleop or robot_node: forward kinematics is
pinocchio's, on the URDF the description generates; obstacles are read straight from the
visualization_msgs Markers (RViz conventions: sphere and cylinder scale = diameter, box
scale = full edges); link-obstacle distances are coal's plain pairwise `distance` between a
capsule per link and each obstacle (no broad phase). A pair is skipped only when a
bounding-sphere test proves it farther than the margin plus 1 mm. Limits are checked by
finite differences of the samples themselves (first and second divided differences
equal the derivative somewhere in between, so a smooth motion inside its limits passes
and any violation of a true limit between samples shows up), never from the velocities
a message claims.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import coal
import numpy as np
import pinocchio as pin
from snake_description.urdf import generate_urdf
from visualization_msgs.msg import Marker

POSITION_TOL = 1e-9          # m or rad
VELOCITY_REL_TOL = 1e-6
ACCELERATION_REL_TOL = 1e-3  # stamps are whole nanoseconds: second differences carry that rounding
CLEARANCE_TOL = 1e-7         # m; coal's GJK tolerance is far below this
SKIP_SLACK = 1e-3            # m; a pair is only skipped when provably this far beyond the margin


@dataclass(frozen=True)
class Solid:
    """One obstacle: coal geometry and placement in base_link, a bounding sphere, a label."""

    geometry: object
    placement: object
    center: np.ndarray
    radius: float
    label: str


@dataclass
class Report:
    """
    What a check found.

    Each violation is (kind, sample index, joint or pair, value, limit).
    """

    samples: int = 0
    pairs_checked: int = 0
    min_clearance: float = np.inf
    violations: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.violations

    def kinds(self) -> set:
        return {v[0] for v in self.violations}

    def merge(self, other: 'Report') -> 'Report':
        self.samples += other.samples
        self.pairs_checked += other.pairs_checked
        self.min_clearance = min(self.min_clearance, other.min_clearance)
        self.violations += other.violations
        return self


def _quaternion_rotation(x, y, z, w) -> np.ndarray:
    n = np.sqrt(x * x + y * y + z * z + w * w)
    return pin.Quaternion(w / n, x / n, y / n, z / n).toRotationMatrix()


def solids_from_markers(markers) -> list[Solid]:
    """Solids of the ADD markers of a MarkerArray (or a list of Markers), in base_link."""
    out = []
    for m in getattr(markers, 'markers', markers):
        if m.action == Marker.DELETEALL:
            out = []
            continue
        if m.action not in (Marker.ADD, Marker.MODIFY):
            continue
        R = _quaternion_rotation(m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
                                 m.pose.orientation.w)
        t = np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])
        s = np.array([m.scale.x, m.scale.y, m.scale.z])
        if m.type == Marker.SPHERE:
            geometry, local_center, radius = coal.Sphere(s[0] / 2), np.zeros(3), s[0] / 2
        elif m.type == Marker.CUBE:
            geometry, local_center = coal.Box(*s), np.zeros(3)
            radius = float(np.linalg.norm(s)) / 2
        elif m.type == Marker.CYLINDER:
            geometry, local_center = coal.Cylinder(s[0] / 2, s[2]), np.zeros(3)
            radius = float(np.hypot(s[0] / 2, s[2] / 2))
        elif m.type == Marker.TRIANGLE_LIST:
            P = np.unique(np.array([[p.x, p.y, p.z] for p in m.points]) * s, axis=0)
            hull = coal.StdVec_Vec3s()
            for p in P:
                hull.append(p)
            geometry = coal.Convex.convexHull(hull, False, '')
            local_center = P.mean(axis=0)
            radius = float(np.max(np.linalg.norm(P - local_center, axis=1)))
        else:
            raise ValueError(f'marker type {m.type} is not an obstacle shape')
        out.append(Solid(geometry, coal.Transform3s(R, t), R @ local_center + t, radius,
                         f'{m.ns}/{m.id}'))
    return out


def _segment_point_distance(A: np.ndarray, B: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Distance from points c (3,) to segments A->B (..., 3)."""
    d = B - A
    dd = np.maximum(np.einsum('...i,...i->...', d, d), 1e-300)
    s = np.clip(np.einsum('...i,...i->...', c - A, d) / dd, 0.0, 1.0)
    return np.linalg.norm(A + s[..., None] * d - c, axis=-1)


class SafetyChecker:
    """Checks sampled joint motions of `model` against its limits and a set of solids."""

    def __init__(self, model, margin: float | None = None):
        self.model = model
        self.margin = model.clearance_margin if margin is None else float(margin)
        self.radius = model.link_radius
        self.pin_model = pin.buildModelFromXML(generate_urdf(model))
        self.pin_data = self.pin_model.createData()
        self.frame_ids = [self.pin_model.getFrameId('base_link')] + [
            self.pin_model.getFrameId(f'link_{i + 1}') for i in range(model.n_joints)]
        self.q_index = [self.pin_model.joints[self.pin_model.getJointId(n)].idx_q
                        for n in model.joint_names]

    def frame_origins(self, Q: np.ndarray) -> np.ndarray:
        """Origins (K, n + 1, 3) in base_link of base_link and link_1..link_n, by pinocchio."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        out = np.empty((Q.shape[0], len(self.frame_ids), 3))
        q_pin = pin.neutral(self.pin_model)
        oMf, frames = self.pin_data.oMf, self.frame_ids
        for k, q in enumerate(Q):
            q_pin[self.q_index] = q
            pin.framesForwardKinematics(self.pin_model, self.pin_data, q_pin)
            base = oMf[frames[0]]
            R_T, t0 = base.rotation.T, base.translation
            for j, f in enumerate(frames):
                out[k, j] = R_T @ (oMf[f].translation - t0)
        return out

    def clearance(self, Q: np.ndarray, solids: list[Solid], report: Report | None = None,
                  cap: float | None = None) -> np.ndarray:
        """
        Minimum link-solid distance (m) per configuration, coal pair by pair; fills `report`.

        Exact where below `cap` (default: margin + 1 mm); above it, a lower bound >= cap
        (pairs a bounding sphere proves that far are not sent to coal).
        """
        cap = self.margin + SKIP_SLACK if cap is None else cap
        frames = self.frame_origins(Q)
        A, B = frames[:, :-1], frames[:, 1:]
        dmin = np.full(frames.shape[0], np.inf)
        request, result = coal.DistanceRequest(), coal.DistanceResult()
        pairs = 0
        for s in solids:
            lower = _segment_point_distance(A, B, s.center) - s.radius - self.radius
            dmin = np.minimum(dmin, np.where(lower >= cap, lower, np.inf).min(axis=1))
            ks, links = np.nonzero(lower < cap)
            # the open pairs' capsule frames in a few numpy calls (per pair, np.cross on
            # 3-vectors cost ten times the coal distance); the same arithmetic as one by one
            a, b = A[ks, links], B[ks, links]
            lengths = [float(np.linalg.norm(d)) for d in b - a]
            long = np.array(lengths) > 0
            axes = np.where(long[:, None], (b - a) / np.where(long, lengths, 1.0)[:, None],
                            [0.0, 0.0, 1.0])
            rotations, centres = _z_to_many(axes), (a + b) / 2
            for n, (k, i) in enumerate(zip(ks, links)):
                capsule = coal.Capsule(self.radius, lengths[n])
                result.clear()
                d = coal.distance(capsule, coal.Transform3s(rotations[n], centres[n]),
                                  s.geometry, s.placement, request, result)
                pairs += 1
                if d < dmin[k]:
                    dmin[k] = d
                if report is not None and d < self.margin - CLEARANCE_TOL:
                    report.violations.append(('clearance', int(k), f'link_{i + 1}~{s.label}',
                                              float(d), self.margin))
        if report is not None:
            report.pairs_checked += pairs
            report.min_clearance = min(report.min_clearance, float(dmin.min(initial=np.inf)))
        return dmin

    def check(self, times, Q, solids: list[Solid] = ()) -> Report:
        """
        Check limits and clearance of the samples Q (K, n) at times (K,) s.

        Positions, finite-difference velocities and accelerations, and clearance of the samples Q
        (K, n) at strictly increasing times (K,) s.
        """
        m = self.model
        t = np.asarray(times, dtype=float)
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        report = Report(samples=Q.shape[0])
        if Q.shape != (t.size, m.n_joints) or not np.all(np.isfinite(Q)):
            report.violations.append(('malformed', -1, '', float('nan'), float('nan')))
            return report
        dt = np.diff(t)
        if np.any(dt <= 0):
            report.violations.append((
                'time', int(np.argmax(dt <= 0)) + 1, '', float(dt.min()), 0.0))
            return report
        low = Q < m.lower - POSITION_TOL
        high = Q > m.upper + POSITION_TOL
        for k, j in zip(*np.nonzero(low | high)):
            report.violations.append(('position', int(k), m.joint_names[j], float(Q[k, j]),
                                      float(m.lower[j] if low[k, j] else m.upper[j])))
        V = np.diff(Q, axis=0) / dt[:, None]
        vlim = m.velocity_limit * (1 + VELOCITY_REL_TOL) + 1e-12
        for k, j in zip(*np.nonzero(np.abs(V) > vlim)):
            report.violations.append(('velocity', int(k) + 1, m.joint_names[j], float(V[k, j]),
                                      float(m.velocity_limit[j])))
        if Q.shape[0] >= 3:
            Acc = 2 * np.diff(V, axis=0) / (t[2:] - t[:-2])[:, None]
            alim = m.acceleration_limit * (1 + ACCELERATION_REL_TOL)
            for k, j in zip(*np.nonzero(np.abs(Acc) > alim)):
                report.violations.append(('acceleration', int(k) + 1, m.joint_names[j], float(Acc[
                    k, j]),
                                          float(m.acceleration_limit[j])))
        if solids:
            self.clearance(Q, list(solids), report)
        return report


def _z_to(u: np.ndarray) -> np.ndarray:
    """Return a rotation taking the z axis onto the unit vector u."""
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, u)
    c = float(np.dot(z, u))
    if c < -1 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


def _z_to_many(U: np.ndarray) -> np.ndarray:
    """Return rotations (N, 3, 3) taking the z axis onto each unit vector of U (N, 3)."""
    V = np.cross([0.0, 0.0, 1.0], U)
    c = U @ np.array([0.0, 0.0, 1.0])
    zero = np.zeros(len(U))
    K = np.stack([np.stack([zero, -V[:, 2], V[:, 1]], axis=-1),
                  np.stack([V[:, 2], zero, -V[:, 0]], axis=-1),
                  np.stack([-V[:, 1], V[:, 0], zero], axis=-1)], axis=1)
    flipped = c < -1 + 1e-12
    R = np.eye(3) + K + K @ K / np.where(flipped, 1.0, 1 + c)[:, None, None]
    R[flipped] = np.diag([1.0, -1.0, -1.0])
    return R


def random_scene(rng: np.random.Generator, checker: SafetyChecker, q_start: np.ndarray,
                 n_obstacles: int = 4, n_via: int = 3, frame_id: str = 'base_link'):
    """
    Return a random obstacle scene near the robot, clear of `q_start`, and via-points.

    Return a random MarkerArray of spheres, boxes, cylinders and tetrahedra placed next to random
    poses of the robot (so they matter), all clear of `q_start` by the margin, and tip via-points
    (n_via, 3) of random configurations at q_start's insertion.
    """
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import MarkerArray
    m = checker.model
    markers = []
    while len(markers) < n_obstacles:
        q = rng.uniform(m.lower, m.upper)
        frames = checker.frame_origins(q)[0]
        i = int(rng.integers(0, frames.shape[0] - 1))
        on_link = frames[i] + rng.uniform() * (frames[i + 1] - frames[i])
        size = rng.uniform(0.004, 0.02)
        direction = rng.normal(size=3)
        center = (on_link
                  + direction / np.linalg.norm(direction) * (m.link_radius + size + rng.uniform(
                      0.0, 0.02)))
        mk = Marker(type=int(rng.choice([Marker.SPHERE, Marker.CUBE, Marker.CYLINDER,
                                         Marker.TRIANGLE_LIST])),
                    action=Marker.ADD, ns='random', id=len(markers) + 1)
        mk.header.frame_id = frame_id
        mk.pose.position.x, mk.pose.position.y, mk.pose.position.z = (float(v) for v in center)
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        o = mk.pose.orientation
        o.x, o.y, o.z, o.w = (float(v) for v in quat)
        if mk.type == Marker.SPHERE:
            mk.scale.x = mk.scale.y = mk.scale.z = 2 * size
        elif mk.type == Marker.CUBE:
            mk.scale.x, mk.scale.y, mk.scale.z = (float(v)
                                                  for v in rng.uniform(0.5, 1.0, 3) * 2 * size)
        elif mk.type == Marker.CYLINDER:
            mk.scale.x = mk.scale.y = float(rng.uniform(0.3, 1.0) * 2 * size)
            mk.scale.z = float(rng.uniform(0.5, 1.0) * 2 * size)
        else:
            v = rng.normal(size=(4, 3))
            v = size * v / np.linalg.norm(v, axis=1, keepdims=True)
            if np.linalg.det(np.stack([v[1] - v[0], v[2] - v[0], v[3] - v[0]])) < 0:
                v[[1, 2]] = v[[2, 1]]
            faces = ((0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3))
            mk.scale.x = mk.scale.y = mk.scale.z = 1.0
            mk.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for f in faces
                         for p in v[list(f)]]
        mk.color.a = 1.0
        if checker.clearance(q_start[None], solids_from_markers([mk]))[0] >= checker.margin + 1e-3:
            markers.append(mk)
    Q = rng.uniform(m.lower, m.upper, size=(n_via, m.n_joints))
    Q[:, 0] = q_start[0]
    via = checker.frame_origins(Q)[:, -1]
    return MarkerArray(markers=markers), via
