"""
Pure geometry for the viewer, without rclpy or viser.

The solids of obstacle markers and their clearance shells, the robot's tip path along a joint
trajectory and the camera framing of a millimetre-scale robot.

Units are SI (m, rad); poses are 4x4 homogeneous transforms in the frame named with them.
Marker conventions (full RViz extents) are those of snake_msgs_bridge.markers.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull
from snake_msgs_bridge.markers import BOX, CYLINDER, MarkerSpec, MESH, SPHERE
from snake_msgs_bridge.urdf_kinematics import UrdfRobot


@dataclass(frozen=True)
class Solid:
    """
    A shape to draw.

    Kind ('sphere', 'box', 'cylinder', 'mesh'), pose (4x4, m) in the scene's root frame, size
    (sphere: (radius,); box: edge lengths (3,); cylinder: (radius, length) along local z), mesh
    vertices (V, 3) and faces (F, 3) in the solid's frame, rgba in [0, 1].
    """

    kind: str
    pose: np.ndarray
    size: tuple = ()
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None
    rgba: tuple = (0.8, 0.3, 0.2, 0.6)


def marker_solid(spec: MarkerSpec, frame_pose: np.ndarray) -> Solid:
    """Return the solid of an ADD marker spec whose frame is at `frame_pose` in the root frame."""
    pose = frame_pose @ np.asarray(spec.pose, dtype=float)
    s = np.asarray(spec.scale, dtype=float)
    if spec.kind == SPHERE:
        return Solid(SPHERE, pose, (s[0] / 2.0,), rgba=spec.color)
    if spec.kind == BOX:
        return Solid(BOX, pose, tuple(s), rgba=spec.color)
    if spec.kind == CYLINDER:
        return Solid(CYLINDER, pose, (s[0] / 2.0, s[2]), rgba=spec.color)
    if spec.kind == MESH:
        pts = np.asarray(spec.points, dtype=float)
        return Solid(MESH, pose, vertices=pts, faces=np.arange(len(pts)).reshape(-1, 3),
                     rgba=spec.color)
    raise ValueError(f'marker {spec.ns!r}/{spec.id}: no solid for kind {spec.kind!r}')


def _unit_sphere_points(n: int = 64) -> np.ndarray:
    """Return `n` points spread over the unit sphere (Fibonacci lattice)."""
    i = np.arange(n) + 0.5
    phi = np.arccos(1.0 - 2.0 * i / n)
    theta = np.pi * (1.0 + 5.0 ** 0.5) * i
    return np.column_stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)])


def _hull_mesh(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and outward-wound faces of the convex hull of points."""
    hull = ConvexHull(points)
    faces = hull.simplices.copy()
    centre = points[hull.vertices].mean(axis=0)
    for k, f in enumerate(faces):
        a, b, c = points[f]
        if np.dot(np.cross(b - a, c - a), a - centre) < 0:
            faces[k] = f[[0, 2, 1]]
    return points, faces


def margin_shell(solid: Solid, margin: float, rgba=(1.0, 0.8, 0.1, 0.3)) -> Solid:
    """
    Return the set of points within `margin` (m) of a solid, drawn translucent.

    An inflated sphere exactly; for a box, cylinder or convex mesh the convex hull of its corners
    (a box's 8, a cylinder's two 32-point rims, a mesh's vertices) each swept by a sphere of radius
    margin sampled on its outward cap. A box's shell is exact at its vertices (distance = margin);
    a cylinder's (32-gon rims) and a mesh's within 7 % below margin.
    """
    if margin <= 0:
        raise ValueError(f'margin {margin} must be positive')
    if solid.kind == SPHERE:
        return Solid(SPHERE, solid.pose, (solid.size[0] + margin,), rgba=rgba)
    dirs = np.vstack([_unit_sphere_points(), np.eye(3), -np.eye(3)])
    if solid.kind == BOX:
        h = np.asarray(solid.size) / 2.0
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)],
                         dtype=float)
        swept = [c * h + margin * dirs[np.all(dirs * c >= -1e-12, axis=1)] for c in signs]
    elif solid.kind == CYLINDER:
        r, length = solid.size
        swept = []
        for a in np.linspace(0, 2 * np.pi, 32, endpoint=False):
            radial = np.array([np.cos(a), np.sin(a), 0.0])
            for z in (-length / 2, length / 2):
                keep = (dirs @ radial >= -1e-12) & (dirs[:, 2] * np.sign(z) >= -1e-12)
                swept.append(r * radial + [0.0, 0.0, z] + margin * dirs[keep])
    else:
        corners = np.unique(np.round(np.asarray(solid.vertices, dtype=float), 12), axis=0)
        swept = [corners[:, None, :] + margin * dirs[None, :, :]]
    vertices, faces = _hull_mesh(np.vstack([np.reshape(p, (-1, 3)) for p in swept]))
    used = np.unique(faces)
    remap = np.full(len(vertices), -1)
    remap[used] = np.arange(len(used))
    return Solid(MESH, solid.pose, vertices=vertices[used], faces=remap[faces], rgba=rgba)


def tip_link(robot: UrdfRobot) -> str:
    """Return the link farthest (in joints) from the root: a serial robot's tip."""
    depth = {robot.root: 0}
    for j in robot.joints:
        depth[j.child] = depth[j.parent] + 1
    return max(depth, key=lambda link: (depth[link], link))


def tip_path(robot: UrdfRobot, joint_names, positions: np.ndarray, link: str) -> np.ndarray:
    """(N, 3) positions (m, root frame) of `link` for N rows of joint positions."""
    out = np.empty((len(positions), 3))
    for k, row in enumerate(np.asarray(positions, dtype=float)):
        out[k] = robot.link_transforms(dict(zip(joint_names, row)))[link][:3, 3]
    return out


@dataclass(frozen=True)
class Framing:
    """
    Where the camera starts (m, root frame, up = +z).

    Its position, the point it looks at, the robot's size (largest extent of its bounding box), a
    floor height just below it and near/far planes fitted to that size (a millimetre robot needs a
    near plane in millimetres).
    """

    position: np.ndarray
    look_at: np.ndarray
    size: float
    floor: float

    @property
    def near(self) -> float:
        return self.size / 200.0

    @property
    def far(self) -> float:
        return self.size * 200.0


def frame_robot(robot: UrdfRobot, positions: dict | None = None, extra_points=()) -> Framing:
    """
    Return the camera framing in which the robot fills the view.

    Camera framing so the robot (its link origins and visuals at `positions`, plus any extra
    points, m) fills the view: looked at from a diagonal at 1.15 x its size.
    """
    poses = robot.link_transforms(positions or {})
    pts = [T[:3, 3] for T in poses.values()]
    for link, visuals in robot.links.items():
        for v in visuals:
            pts.append((poses[link] @ v.origin)[:3, 3])
    pts += [np.asarray(p, dtype=float) for p in extra_points]
    pts = np.array(pts)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    size = float(np.max(hi - lo))
    if not np.isfinite(size) or size < 1e-6:
        size = 1.0
    centre = (lo + hi) / 2.0
    direction = np.array([1.0, -1.2, 0.8])
    direction /= np.linalg.norm(direction)
    return Framing(centre + 1.15 * size * direction, centre, size, float(lo[2] - 0.1 * size))
