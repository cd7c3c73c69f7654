"""
visualization_msgs Marker / MarkerArray <-> plain obstacle specs (robot-agnostic).

A `MarkerSpec` is what a Marker says about one solid, in SI units, without any message
type: its key (ns, id), the action, the shape kind, the RViz scale and a 4x4 pose in the
marker's frame. RViz conventions are kept exactly:

- sphere (Marker.SPHERE): scale = (diameter, diameter, diameter); unequal values would be
  an ellipsoid and are rejected;
- box (Marker.CUBE): scale = full edge lengths (x, y, z), not half extents;
- cylinder (Marker.CYLINDER): scale = (diameter, diameter, height) along the local z axis;
- convex mesh (Marker.TRIANGLE_LIST): every three points form a triangle; RViz multiplies
  the points by scale, so a spec's `points` are already scaled (and its scale is (1, 1, 1)).

Conversion errors are MessageError with reason 'unknown_type', 'unknown_action',
'bad_size' (zero, negative, NaN or infinite, or an ellipsoid/elliptic cylinder),
'bad_mesh', 'wrong_frame', 'non_finite' or 'bad_orientation'.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple, Sequence

from geometry_msgs.msg import Point
import numpy as np
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from .errors import MessageError
from .geometry import check_frame, matrix_to_pose, point_to_array, pose_to_matrix
from .stamps import ns_to_time

SPHERE, BOX, CYLINDER, MESH = 'sphere', 'box', 'cylinder', 'mesh'
ADD, DELETE, DELETEALL = 'add', 'delete', 'deleteall'

_KIND_OF_TYPE = {Marker.SPHERE: SPHERE, Marker.CUBE: BOX, Marker.CYLINDER: CYLINDER,
                 Marker.TRIANGLE_LIST: MESH}
_TYPE_OF_KIND = {v: k for k, v in _KIND_OF_TYPE.items()}
_ACTION_OF_CODE = {Marker.ADD: ADD, Marker.DELETE: DELETE, Marker.DELETEALL: DELETEALL}
_CODE_OF_ACTION = {ADD: Marker.ADD, DELETE: Marker.DELETE, DELETEALL: Marker.DELETEALL}
_TYPE_NAMES = {Marker.ARROW: 'ARROW', Marker.LINE_STRIP: 'LINE_STRIP',
               Marker.LINE_LIST: 'LINE_LIST', Marker.CUBE_LIST: 'CUBE_LIST',
               Marker.SPHERE_LIST: 'SPHERE_LIST', Marker.POINTS: 'POINTS',
               Marker.TEXT_VIEW_FACING: 'TEXT_VIEW_FACING', Marker.MESH_RESOURCE: 'MESH_RESOURCE'}


@dataclass(frozen=True)
class MarkerSpec:
    """
    One marker as plain values.

    ns, id: the marker's key. action: 'add' (ADD and MODIFY), 'delete' or 'deleteall'.
    kind: 'sphere', 'box', 'cylinder' or 'mesh' (None for deletions).
    scale: (3,) RViz scale in m (full extents, see the module docstring).
    pose: (4, 4) pose of the solid in the marker's frame (m).
    points: (3k, 3) triangle corners of a mesh in the solid's frame, already scaled (m).
    color: (r, g, b, a) in [0, 1]; text: a free label (the obstacle's name).
    """

    ns: str
    id: int  # noqa: A003 (the Marker field)
    action: str = ADD
    kind: str | None = None
    scale: np.ndarray = field(default_factory=lambda: np.ones(3))
    pose: np.ndarray = field(default_factory=lambda: np.eye(4))
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    color: tuple = (0.8, 0.3, 0.2, 0.6)
    text: str = ''


class Rejected(NamedTuple):
    """A marker of an array that could not be converted: its index, key and the error."""

    index: int
    ns: str
    id: int  # noqa: A003 (the Marker field)
    error: MessageError


def _positive_scale(m: Marker) -> np.ndarray:
    s = np.array([m.scale.x, m.scale.y, m.scale.z], dtype=float)
    if not np.all(np.isfinite(s)) or np.any(s <= 0.0):
        raise MessageError('bad_size', f'marker {m.ns!r}/{m.id}: scale {s.tolist()} must be '
                                       'finite and positive in x, y and z (RViz full extents, m)')
    return s


def marker_to_spec(m: Marker, expected_frame: str) -> MarkerSpec:
    """
    Return the spec of one Marker; raises MessageError saying which marker and why.

    Deletions need only ns and id (DELETEALL not even those); their frame is not checked.
    """
    action = _ACTION_OF_CODE.get(m.action)
    if action is None:
        raise MessageError('unknown_action', f'marker {m.ns!r}/{m.id}: action {m.action} is not '
                                             'ADD/MODIFY (0), DELETE (2) or DELETEALL (3)')
    if action != ADD:
        return MarkerSpec(ns=m.ns, id=int(m.id), action=action)
    kind = _KIND_OF_TYPE.get(m.type)
    if kind is None:
        name = _TYPE_NAMES.get(m.type, str(m.type))
        raise MessageError('unknown_type', f'marker {m.ns!r}/{m.id}: type {name} is not an '
                                           'obstacle shape; use SPHERE, CUBE, CYLINDER or '
                                           'TRIANGLE_LIST')
    try:
        check_frame(m.header.frame_id, expected_frame)
    except MessageError as e:
        raise MessageError('wrong_frame', f'marker {m.ns!r}/{m.id}: {e}') from None
    try:
        pose = pose_to_matrix(m.pose)
    except MessageError as e:
        raise MessageError(e.reason, f'marker {m.ns!r}/{m.id}: pose: {e}') from None
    scale = _positive_scale(m)
    points = np.zeros((0, 3))
    if kind == SPHERE and not np.allclose(scale, scale[0], rtol=1e-9, atol=0.0):
        raise MessageError('bad_size', f'marker {m.ns!r}/{m.id}: a sphere needs equal scale x, '
                                       f'y, z (its diameter), got {scale.tolist()}')
    if kind == CYLINDER and not np.isclose(scale[0], scale[1], rtol=1e-9, atol=0.0):
        raise MessageError('bad_size', f'marker {m.ns!r}/{m.id}: a cylinder needs scale x == y '
                                       f'(its diameter), got {scale.tolist()}')
    if kind == MESH:
        if len(m.points) < 12 or len(m.points) % 3:
            raise MessageError('bad_mesh', f'marker {m.ns!r}/{m.id}: a TRIANGLE_LIST needs a '
                                           'multiple of 3 points and at least 4 triangles, got '
                                           f'{len(m.points)} points')
        try:
            points = np.array([point_to_array(p) for p in m.points]) * scale
        except MessageError as e:
            raise MessageError('bad_mesh', f'marker {m.ns!r}/{m.id}: {e}') from None
        scale = np.ones(3)
    c = m.color
    return MarkerSpec(ns=m.ns, id=int(m.id), action=ADD, kind=kind, scale=scale, pose=pose,
                      points=points,
                      color=(float(c.r), float(c.g), float(c.b), float(c.a)), text=m.text)


def spec_to_marker(spec: MarkerSpec, stamp_ns: int, frame_id: str) -> Marker:
    """Return the Marker of a spec (ADD with its shape, or a DELETE/DELETEALL)."""
    m = Marker()
    m.header.stamp = ns_to_time(stamp_ns)
    m.header.frame_id = frame_id
    m.ns, m.id = spec.ns, int(spec.id)
    m.action = _CODE_OF_ACTION[spec.action]
    if spec.action != ADD:
        return m
    if spec.kind not in _TYPE_OF_KIND:
        raise ValueError(f'unknown obstacle kind {spec.kind!r}')
    m.type = _TYPE_OF_KIND[spec.kind]
    m.pose = matrix_to_pose(np.asarray(spec.pose, dtype=float))
    m.scale.x, m.scale.y, m.scale.z = (float(v) for v in spec.scale)
    if spec.kind == MESH:
        m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in spec.points]
    m.color = ColorRGBA(r=float(spec.color[0]), g=float(spec.color[1]), b=float(spec.color[2]),
                        a=float(spec.color[3]))
    m.text = spec.text
    return m


def marker_array_to_specs(msg: MarkerArray, expected_frame: str) -> tuple[list[MarkerSpec],
                                                                          list[Rejected]]:
    """Specs of every convertible marker, in order, and the rejected ones with their errors."""
    specs, rejected = [], []
    for i, m in enumerate(msg.markers):
        try:
            specs.append(marker_to_spec(m, expected_frame))
        except MessageError as e:
            rejected.append(Rejected(i, m.ns, int(m.id), e))
    return specs, rejected


def specs_to_marker_array(specs: Sequence[MarkerSpec], stamp_ns: int, frame_id: str,
                          clear_first: bool = False) -> MarkerArray:
    """
    Return a MarkerArray of the specs.

    With clear_first, a DELETEALL leads (a full set for RViz).
    """
    markers = [spec_to_marker(
        MarkerSpec(ns='', id=0, action=DELETEALL), stamp_ns, frame_id)] if clear_first else []
    markers += [spec_to_marker(s, stamp_ns, frame_id) for s in specs]
    return MarkerArray(markers=markers)
