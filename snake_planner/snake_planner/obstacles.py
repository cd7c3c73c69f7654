"""
Obstacles: the value type, scene files and the obstacle set (no rclpy, no messages).

An obstacle is a convex solid in `base_link`: a sphere, a box, a cylinder or a convex mesh,
with a 4x4 pose (m) and a key (ns, id). Sizes are SI and *semantic*, not RViz scales:

- sphere:   dims = (radius,)
- box:      dims = (lx, ly, lz), full edge lengths along the local axes
- cylinder: dims = (radius, length), axis along local z, centred on the pose origin
- mesh:     vertices (V, 3) in the local frame, faces (F, 3) vertex indices; must be convex

Scene file (YAML), poses in base_link, xyz in m and rpy in rad (URDF convention, R = Rz Ry Rx):

    frame: base_link
    obstacles:
      - {id: 1, name: liver, type: sphere, radius: 0.012, xyz: [0.2, 0.0, 0.1]}
      - {id: 2, name: rib, type: box, size: [0.01, 0.02, 0.03], xyz: [...], rpy: [...]}
      - {id: 3, name: vessel, type: cylinder, radius: 0.004, length: 0.05, xyz: [...]}
      - {id: 4, name: node, type: mesh, vertices: [[x, y, z], ...], faces: [[0, 1, 2], ...]}
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np
from snake_description.model import rpy_to_matrix
import yaml

SPHERE, BOX, CYLINDER, MESH = 'sphere', 'box', 'cylinder', 'mesh'
KINDS = (SPHERE, BOX, CYLINDER, MESH)
_N_DIMS = {SPHERE: 1, BOX: 3, CYLINDER: 2, MESH: 0}
DEFAULT_NS = 'scene'


class ObstacleError(ValueError):
    """
    A malformed obstacle or scene.

    `reason` is a machine-readable code ('unknown_type', 'bad_size', 'bad_mesh', 'not_convex',
    'bad_pose', 'wrong_frame', 'duplicate_id', 'bad_scene').
    """

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


def _ro(a, dtype=float) -> np.ndarray:
    a = np.array(a, dtype=dtype)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Obstacle:
    """A convex obstacle in base_link (see the module docstring for `dims` per kind)."""

    id: int  # noqa: A003 (the Marker field)
    kind: str
    pose: np.ndarray
    dims: np.ndarray = field(default_factory=lambda: _ro(np.zeros(0)))
    vertices: np.ndarray = field(default_factory=lambda: _ro(np.zeros((0, 3))))
    faces: np.ndarray = field(default_factory=lambda: _ro(np.zeros((0, 3)), int))
    name: str = ''
    ns: str = DEFAULT_NS

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ObstacleError('unknown_type', f'obstacle {self.label}: unknown type '
                                                f'{self.kind!r}; use one of {list(KINDS)}')
        pose = np.array(self.pose, dtype=float)
        if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
            raise ObstacleError('bad_pose',
                                f'obstacle {self.label}: pose must be a finite 4x4 matrix')
        R = pose[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ObstacleError('bad_pose',
                                f'obstacle {self.label}: pose rotation is not a rotation')
        object.__setattr__(self, 'pose', _ro(pose))
        dims = np.array(self.dims, dtype=float).reshape(-1)
        if dims.size != _N_DIMS[self.kind]:
            raise ObstacleError('bad_size', f'obstacle {self.label}: a {self.kind} needs '
                                            f'{_N_DIMS[self.kind]} size values, got '
                                            f'{dims.tolist()}')
        if not np.all(np.isfinite(dims)) or np.any(dims <= 0):
            raise ObstacleError('bad_size', f'obstacle {self.label}: sizes {dims.tolist()} must '
                                            'be finite and positive (m)')
        object.__setattr__(self, 'dims', _ro(dims))
        if self.kind == MESH:
            v = np.array(self.vertices, dtype=float).reshape(-1, 3)
            f = np.array(self.faces, dtype=int).reshape(-1, 3)
            _check_convex_mesh(self.label, v, f)
            object.__setattr__(self, 'vertices', _ro(v))
            object.__setattr__(self, 'faces', _ro(f, int))
        else:
            object.__setattr__(self, 'vertices', _ro(np.zeros((0, 3))))
            object.__setattr__(self, 'faces', _ro(np.zeros((0, 3)), int))

    @property
    def key(self) -> tuple[str, int]:
        return (self.ns, int(self.id))

    @property
    def label(self) -> str:
        return f'{self.ns}/{self.id}' + (f' ({self.name})' if self.name else '')

    def core(self) -> tuple[np.ndarray, np.ndarray, float]:
        """
        Return an inner segment and a radius whose capsule contains the solid.

        Return an inner segment (P0, P1) in base_link (m) lying inside the solid, and a radius R
        (m) such that the capsule of radius R about it contains the solid. So for any point x:
        dist(x, segment) - R <= dist(x, solid) <= dist(x, segment). sphere: its centre, R = radius
        (exact); cylinder: its axis, R = radius; box: the central line along its longest edge, R =
        half the diagonal of the cross-section; mesh: the vertex centroid (a point), R = the
        farthest vertex from it.
        """
        if self.kind == SPHERE:
            a = b = np.zeros(3)
            R = float(self.dims[0])
        elif self.kind == CYLINDER:
            a, b = np.array([0.0, 0.0, -0.5 * self.dims[1]]), np.array([0.0, 0.0,
                                                                        0.5 * self.dims[1]])
            R = float(self.dims[0])
        elif self.kind == BOX:
            k = int(np.argmax(self.dims))
            a, b = np.zeros(3), np.zeros(3)
            a[k], b[k] = -0.5 * self.dims[k], 0.5 * self.dims[k]
            R = float(0.5 * np.linalg.norm(np.delete(self.dims, k)))
        else:
            a = b = self.vertices.mean(axis=0)
            R = float(np.max(np.linalg.norm(self.vertices - a, axis=1)))
        Rm, t = self.pose[:3, :3], self.pose[:3, 3]
        return Rm @ a + t, Rm @ b + t, R


def _check_convex_mesh(label: str, v: np.ndarray, f: np.ndarray) -> None:
    if len(v) < 4 or len(f) < 4:
        raise ObstacleError('bad_mesh',
                            f'obstacle {label}: a mesh needs >= 4 vertices and >= 4 faces')
    if not np.all(np.isfinite(v)):
        raise ObstacleError('bad_mesh', f'obstacle {label}: mesh vertices must be finite')
    if f.min() < 0 or f.max() >= len(v):
        raise ObstacleError('bad_mesh',
                            f'obstacle {label}: a face index is outside 0..{len(v) - 1}')
    scale = np.ptp(v, axis=0).max()
    if scale <= 0:
        raise ObstacleError('bad_mesh', f'obstacle {label}: the mesh is degenerate')
    centroid = v.mean(axis=0)
    for tri in f:
        a, b, c = v[tri]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm <= 1e-12 * scale * scale:
            raise ObstacleError('bad_mesh', f'obstacle {label}: face {tri.tolist()} is degenerate')
        n /= norm
        if np.dot(n, centroid - a) > 0:  # orient outwards
            n = -n
        if np.max((v - a) @ n) > 1e-9 * scale:
            raise ObstacleError('not_convex', f'obstacle {label}: vertices lie outside the plane '
                                              f'of face {tri.tolist()}; only convex meshes are '
                                              'supported')


def pose_from_xyz_rpy(xyz, rpy=(0.0, 0.0, 0.0)) -> np.ndarray:
    """4x4 pose of a translation (m) and fixed-axis roll, pitch, yaw (rad; R = Rz Ry Rx)."""
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix(np.asarray(rpy, dtype=float))
    T[:3, 3] = np.asarray(xyz, dtype=float)
    return T


def obstacle_from_dict(doc: Mapping, ns: str = DEFAULT_NS) -> Obstacle:
    """One scene entry (see the module docstring) as an Obstacle; raises ObstacleError."""
    try:
        kind = doc['type']
        oid = int(doc['id'])
        pose = pose_from_xyz_rpy(doc.get('xyz', (0, 0, 0)), doc.get('rpy', (0, 0, 0)))
    except (KeyError, TypeError, ValueError) as e:
        raise ObstacleError(
            'bad_scene', f'scene entry {dict(doc)!r}: needs id, type, xyz ({e})') from None
    name = str(doc.get('name', ''))
    try:
        if kind == SPHERE:
            return Obstacle(oid, kind, pose, dims=[doc['radius']], name=name, ns=ns)
        if kind == BOX:
            return Obstacle(oid, kind, pose, dims=doc['size'], name=name, ns=ns)
        if kind == CYLINDER:
            return Obstacle(oid, kind, pose, dims=[doc['radius'], doc['length']], name=name, ns=ns)
        if kind == MESH:
            return Obstacle(oid, kind, pose, vertices=doc['vertices'], faces=doc['faces'],
                            name=name, ns=ns)
    except KeyError as e:
        raise ObstacleError('bad_scene', f'scene entry {oid} ({kind}): missing {e}') from None
    raise ObstacleError('unknown_type',
                        f'scene entry {oid}: unknown type {kind!r}; use one of {list(KINDS)}')


def load_scene(path: str | Path, expected_frame: str = 'base_link') -> tuple[Obstacle, ...]:
    """Return the obstacles of a scene YAML file; raises ObstacleError on a malformed file."""
    with open(path, encoding='utf-8') as f:
        doc = yaml.safe_load(f) or {}
    frame = doc.get('frame', expected_frame)
    if frame != expected_frame:
        raise ObstacleError('wrong_frame',
                            f'scene {path}: frame {frame!r}; scenes must be in {expected_frame!r}')
    obstacles = tuple(obstacle_from_dict(d, str(doc.get('ns', DEFAULT_NS)))
                      for d in doc.get('obstacles') or ())
    keys = [o.key for o in obstacles]
    if len(set(keys)) != len(keys):
        raise ObstacleError(
            'duplicate_id',
            f'scene {path}: obstacle ids must be unique, got {[k[1] for k in keys]}')
    return obstacles


def scene_dir() -> Path:
    """Folder of the built-in scenes (installed share dir, else the source tree)."""
    try:
        from ament_index_python.packages import get_package_share_directory
        shared = Path(get_package_share_directory('snake_planner')) / 'config' / 'scenes'
        if shared.is_dir():
            return shared
    except (ImportError, LookupError, ValueError):
        pass
    return Path(__file__).resolve().parent.parent / 'config' / 'scenes'


def scene_path(name_or_path: str) -> Path:
    """
    Return a built-in scene by name ('default', 'empty', ...) or a path to a YAML file.

    A value with a '/' or a .yaml/.yml suffix is a path (a file without the suffix too:
    /etc/passwd is read, and refused as no scene, not looked up as /etc/passwd.yaml).
    """
    p = Path(name_or_path)
    if p.suffix in ('.yaml', '.yml') or '/' in str(name_or_path):
        return p
    return scene_dir() / f'{name_or_path}.yaml'


class ObstacleSet:
    """The current obstacles keyed by (ns, id), in insertion order; mutated by updates."""

    def __init__(self, obstacles: Iterable[Obstacle] = ()):
        self._items: dict[tuple[str, int], Obstacle] = {}
        for o in obstacles:
            self.put(o)

    def put(self, obstacle: Obstacle) -> None:
        """Add, or replace the obstacle with the same key."""
        self._items[obstacle.key] = obstacle

    def delete(self, ns: str, oid: int) -> bool:
        """Remove by key; False when there was none."""
        return self._items.pop((ns, int(oid)), None) is not None

    def clear(self) -> None:
        self._items.clear()

    def obstacles(self) -> tuple[Obstacle, ...]:
        return tuple(self._items.values())

    def __len__(self) -> int:
        return len(self._items)


def same_obstacles(a: Sequence[Obstacle], b: Sequence[Obstacle]) -> bool:
    """Return True when two obstacle lists describe the same solids (keys, kinds, poses, sizes)."""
    if len(a) != len(b):
        return False
    for x, y in zip(sorted(a, key=lambda o: o.key), sorted(b, key=lambda o: o.key)):
        if x.key != y.key or x.kind != y.kind or not np.array_equal(x.pose, y.pose) \
                or not np.array_equal(
                    x.dims, y.dims) or not np.array_equal(x.vertices, y.vertices) \
                or not np.array_equal(x.faces, y.faces):
            return False
    return True
