"""
Obstacle <-> bridge MarkerSpec (RViz scales).

Obstacle <-> bridge MarkerSpec (RViz scales), shared by obstacle_node, planner_node and
teleoperation. RViz scale is the full extent: a sphere of radius r has scale 2r; a cylinder of
radius r and length l has scale (2r, 2r, l); a box's scale is its edge lengths; a mesh is a
TRIANGLE_LIST of its faces.
"""
from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np
from snake_msgs_bridge.errors import MessageError
from snake_msgs_bridge.markers import ADD, DELETE, DELETEALL, MarkerSpec

from .obstacles import BOX, CYLINDER, MESH, Obstacle, ObstacleError, ObstacleSet, SPHERE

_COLORS = {SPHERE: (0.85, 0.35, 0.3, 0.7), BOX: (0.9, 0.85, 0.7, 0.7), CYLINDER: (0.7, 0.2, 0.2,
                                                                                  0.7),
           MESH: (0.5, 0.6, 0.3, 0.7)}


def obstacle_to_spec(o: Obstacle) -> MarkerSpec:
    """Return the MarkerSpec (ADD) of an obstacle."""
    points = np.zeros((0, 3))
    if o.kind == SPHERE:
        scale = np.full(3, 2.0 * o.dims[0])
    elif o.kind == BOX:
        scale = np.array(o.dims)
    elif o.kind == CYLINDER:
        scale = np.array([2.0 * o.dims[0], 2.0 * o.dims[0], o.dims[1]])
    else:
        scale = np.ones(3)
        points = o.vertices[o.faces.reshape(-1)]
    return MarkerSpec(ns=o.ns, id=int(o.id), action=ADD, kind=o.kind, scale=scale,
                      pose=np.array(o.pose), points=points, color=_COLORS[o.kind], text=o.name)


def spec_to_obstacle(spec: MarkerSpec) -> Obstacle:
    """
    Return the obstacle of an ADD spec.

    Raises MessageError (reasons of ObstacleError, e.g. 'not_convex', 'bad_mesh', 'bad_size').
    """
    s = np.asarray(spec.scale, dtype=float)
    try:
        if spec.kind == SPHERE:
            return Obstacle(spec.id, SPHERE, spec.pose, dims=[s[0] / 2.0], name=spec.text,
                            ns=spec.ns)
        if spec.kind == BOX:
            return Obstacle(spec.id, BOX, spec.pose, dims=s, name=spec.text, ns=spec.ns)
        if spec.kind == CYLINDER:
            return Obstacle(spec.id, CYLINDER, spec.pose, dims=[s[0] / 2.0, s[2]], name=spec.text,
                            ns=spec.ns)
        if spec.kind == MESH:
            pts = np.asarray(spec.points, dtype=float)
            vertices, faces = np.unique(np.round(pts, 12), axis=0, return_inverse=True)
            return Obstacle(spec.id, MESH, spec.pose, vertices=vertices, faces=faces.reshape(
                -1, 3),
                            name=spec.text, ns=spec.ns)
    except ObstacleError as e:
        raise MessageError(e.reason, f'marker {spec.ns!r}/{spec.id}: {e}') from None
    raise MessageError('unknown_type',
                       f'marker {spec.ns!r}/{spec.id}: unknown obstacle kind {spec.kind!r}')


def apply_specs(obstacles: ObstacleSet, specs: Iterable[MarkerSpec]) -> list[tuple[str, int,
                                                                                   MessageError]]:
    """
    Apply ADD/MODIFY, DELETE (by ns + id) and DELETEALL specs in order.

    Returns the (ns, id, error) of every spec that could not be applied (the others are).
    """
    rejected = []
    for spec in specs:
        if spec.action == DELETEALL:
            obstacles.clear()
        elif spec.action == DELETE:
            if not obstacles.delete(spec.ns, spec.id):
                rejected.append((spec.ns, spec.id, MessageError(
                    'unknown_marker', f'marker {spec.ns!r}/{spec.id}: DELETE of an obstacle that '
                                      'does not exist')))
        else:
            try:
                obstacles.put(spec_to_obstacle(spec))
            except MessageError as e:
                rejected.append((spec.ns, spec.id, e))
    return rejected


def obstacles_from_specs(specs: Sequence[MarkerSpec]) -> tuple[Obstacle, ...]:
    """
    Return the obstacle set a full-set MarkerArray (e.g. /snake/obstacles) describes.

    Raises MessageError on the first spec that is not a valid obstacle.
    """
    current = ObstacleSet()
    rejected = apply_specs(current, specs)
    if rejected:
        raise rejected[0][2]
    return current.obstacles()
