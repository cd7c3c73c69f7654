"""
Any robot's URDF as a kinematic tree.

Parse the XML, then place every link for given joint positions (what robot_state_publisher
computes), without rclpy and without knowing the robot.

Frames and units are the URDF's own: metres and radians; a joint's `origin` is the pose
of the joint frame in its parent link's frame (rpy = fixed-axis roll about x, then pitch
about y, then yaw about z, R = Rz(yaw) Ry(pitch) Rx(roll)); revolute and continuous
joints rotate about `axis` (in the joint frame), prismatic ones slide along it. The tree's
root link (the one no joint has as child) is the frame every link pose is given in.

Supported joint types: fixed, revolute, continuous, prismatic. floating and planar joints
(whose state is not one number) are rejected with UrdfError('unsupported_joint').
Errors are UrdfError with `reason` in {'bad_xml', 'not_urdf', 'bad_value',
'unknown_link', 'unsupported_joint', 'not_a_tree'}.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Mapping
import xml.etree.ElementTree as ET

import numpy as np

FIXED, REVOLUTE, CONTINUOUS, PRISMATIC = 'fixed', 'revolute', 'continuous', 'prismatic'
MOVING = (REVOLUTE, CONTINUOUS, PRISMATIC)
BOX, CYLINDER, SPHERE, MESH = 'box', 'cylinder', 'sphere', 'mesh'


class UrdfError(ValueError):
    """A URDF that cannot be used; `reason` is a machine-readable code."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """3x3 rotation of URDF rpy (rad): Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """3x3 rotation by `angle` (rad) about the unit vector `axis` (Rodrigues)."""
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    C = 1.0 - c
    return np.array([[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                     [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                     [z * x * C - y * s, z * y * C + x * s, c + z * z * C]])


@dataclass(frozen=True)
class Visual:
    """
    One visual of a link: shape kind, its pose in the link frame (4x4, m) and size.

    box: size = (x, y, z) edge lengths; cylinder: (radius, length) along local z;
    sphere: (radius,); mesh: `mesh` = the filename as written, size = its scale (3,).
    rgba in [0, 1] (the material's colour; None when the URDF gives none).
    """

    kind: str
    origin: np.ndarray
    size: tuple
    rgba: tuple | None = None
    mesh: str = ''


@dataclass(frozen=True)
class Joint:
    """
    A URDF joint.

    Origin (4x4, joint frame in the parent link's frame), unit axis, limits (rad or m; -inf/inf
    when absent or continuous) and velocity limit.
    """

    name: str
    type: str  # noqa: A003 (the URDF attribute)
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    lower: float = -math.inf
    upper: float = math.inf
    velocity: float = math.inf

    def motion(self, q: float) -> np.ndarray:
        """4x4 transform the joint's motion adds after its origin, at position q."""
        T = np.eye(4)
        if self.type in (REVOLUTE, CONTINUOUS):
            T[:3, :3] = axis_angle_matrix(self.axis, q)
        elif self.type == PRISMATIC:
            T[:3, 3] = self.axis * q
        return T

    def transform(self, q: float = 0.0) -> np.ndarray:
        """Pose (4x4) of the child link in the parent link's frame at position q."""
        return self.origin @ self.motion(q) if self.type in MOVING else self.origin


@dataclass(frozen=True)
class UrdfRobot:
    """
    The parsed tree.

    Name, root link, links (name -> visuals) and joints ordered so that each joint's parent is
    placed before it (root first).
    """

    name: str
    root: str
    links: Mapping[str, tuple[Visual, ...]]
    joints: tuple[Joint, ...]
    by_child: Mapping[str, Joint] = field(default_factory=dict)

    @property
    def moving_joints(self) -> tuple[Joint, ...]:
        """Return the joints taking a position (revolute, continuous, prismatic), in tree order."""
        return tuple(j for j in self.joints if j.type in MOVING)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.moving_joints)

    def link_transforms(self, positions: Mapping[str, float]) -> dict[str, np.ndarray]:
        """
        Return the pose (4x4, m) of every link in the root link's frame.

        Pose (4x4, m) of every link in the root link's frame for joint positions by name (rad or
        m). A moving joint missing from `positions` is placed at 0; names that are no joint of this
        robot are ignored here (see unknown_joints).
        """
        poses = {self.root: np.eye(4)}
        for j in self.joints:
            poses[j.child] = poses[j.parent] @ j.transform(float(positions.get(j.name, 0.0)))
        return poses

    def unknown_joints(self, names) -> list[str]:
        """Return the names that are no moving joint of this robot."""
        known = set(self.joint_names)
        return [n for n in names if n not in known]


def _floats(text: str | None, n: int, what: str, default: tuple) -> tuple:
    if text is None:
        return default
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError:
        raise UrdfError('bad_value', f'{what}: {text!r} is not {n} numbers') from None
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise UrdfError('bad_value', f'{what}: {text!r} is not {n} finite numbers')
    return values


def _origin(el: ET.Element | None, what: str) -> np.ndarray:
    T = np.eye(4)
    if el is None:
        return T
    T[:3, 3] = _floats(el.get('xyz'), 3, f'{what} origin xyz', (0.0, 0.0, 0.0))
    T[:3, :3] = rpy_matrix(*_floats(el.get('rpy'), 3, f'{what} origin rpy', (0.0, 0.0, 0.0)))
    return T


def _visual(el: ET.Element, link: str, materials: dict) -> Visual | None:
    geometry = el.find('geometry')
    if geometry is None or len(geometry) == 0:
        return None
    shape = geometry[0]
    what = f'link {link!r} visual {shape.tag}'
    mat = el.find('material')
    rgba = None
    if mat is not None:
        color = mat.find('color')
        if color is not None:
            rgba = _floats(color.get('rgba'), 4, f'{what} colour', (0.6, 0.6, 0.6, 1.0))
        else:
            rgba = materials.get(mat.get('name'))
    origin = _origin(el.find('origin'), what)
    if shape.tag == BOX:
        return Visual(BOX, origin, _floats(shape.get('size'), 3, f'{what} size', (0.0,) * 3), rgba)
    if shape.tag == CYLINDER:
        size = (_floats(shape.get('radius'), 1, f'{what} radius', (0.0,))[0],
                _floats(shape.get('length'), 1, f'{what} length', (0.0,))[0])
        return Visual(CYLINDER, origin, size, rgba)
    if shape.tag == SPHERE:
        return Visual(SPHERE, origin, _floats(shape.get('radius'), 1, f'{what} radius', (0.0,)),
                      rgba)
    if shape.tag == MESH:
        scale = _floats(shape.get('scale'), 3, f'{what} scale', (1.0, 1.0, 1.0))
        return Visual(MESH, origin, scale, rgba, mesh=shape.get('filename', ''))
    return None


def parse_urdf(text: str) -> UrdfRobot:
    """
    Return the kinematic tree and visuals of a URDF string.

    Raises UrdfError saying what is wrong.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise UrdfError('bad_xml', f'URDF is not well-formed XML: {e}') from None
    if root.tag != 'robot':
        raise UrdfError('not_urdf', f'root element is <{root.tag}>, not <robot>')
    materials = {}
    for m in root.findall('material'):
        color = m.find('color')
        if color is not None:
            materials[m.get('name')] = _floats(color.get('rgba'), 4,
                                               f'material {m.get("name")!r}', (0.6,) * 4)
    links = {}
    for el in root.findall('link'):
        name = el.get('name')
        visuals = (_visual(v, name, materials) for v in el.findall('visual'))
        links[name] = tuple(v for v in visuals if v is not None)
    if not links:
        raise UrdfError('not_urdf', 'URDF has no <link>')
    joints = []
    for el in root.findall('joint'):
        name, kind = el.get('name'), el.get('type')
        if kind not in (FIXED, *MOVING):
            raise UrdfError('unsupported_joint', f'joint {name!r} has type {kind!r}; supported: '
                                                 'fixed, revolute, continuous, prismatic')
        parent, child = el.find('parent'), el.find('child')
        if parent is None or child is None:
            raise UrdfError('not_a_tree', f'joint {name!r} lacks <parent> or <child>')
        parent, child = parent.get('link'), child.get('link')
        for link in (parent, child):
            if link not in links:
                raise UrdfError('unknown_link',
                                f'joint {name!r} names link {link!r}, which is not defined')
        axis_el = el.find('axis')
        axis = np.array(_floats(axis_el.get('xyz') if axis_el is not None else None, 3,
                                f'joint {name!r} axis', (1.0, 0.0, 0.0)))
        norm = float(np.linalg.norm(axis))
        if kind in MOVING and norm < 1e-12:
            raise UrdfError('bad_value', f'joint {name!r} has a zero axis')
        lower, upper, velocity = -math.inf, math.inf, math.inf
        limit = el.find('limit')
        if limit is not None and kind != CONTINUOUS:
            lower = _floats(limit.get('lower'), 1, f'joint {name!r} lower', (0.0,))[0]
            upper = _floats(limit.get('upper'), 1, f'joint {name!r} upper', (0.0,))[0]
        if limit is not None and limit.get('velocity') is not None:
            velocity = _floats(limit.get('velocity'), 1, f'joint {name!r} velocity',
                               (math.inf,))[0]
        joints.append(Joint(name, kind, parent, child, _origin(el.find('origin'),
                                                               f'joint {name!r}'),
                            axis / norm if norm > 0 else axis, lower, upper, velocity))
    by_child = {}
    for j in joints:
        if j.child in by_child:
            raise UrdfError('not_a_tree', f'link {j.child!r} is the child of two joints')
        by_child[j.child] = j
    roots = [name for name in links if name not in by_child]
    if len(roots) != 1:
        raise UrdfError('not_a_tree', f'URDF needs exactly one root link, found {roots}')
    children: dict[str, list[Joint]] = {}
    for j in joints:
        children.setdefault(j.parent, []).append(j)
    ordered, stack = [], [roots[0]]
    while stack:
        link = stack.pop()
        for j in reversed(children.get(link, [])):
            ordered.append(j)
            stack.append(j.child)
    if len(ordered) != len(joints):
        raise UrdfError('not_a_tree', 'URDF joints form a loop')
    return UrdfRobot(root.get('name', ''), roots[0], links, tuple(ordered), by_child)
