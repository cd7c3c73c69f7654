"""
Independent safety checks for planner tests (not a test module).

Nothing here uses snake_planner.collision: forward kinematics is snake_description's 4x4 DH
product, every link capsule is checked against every obstacle with coal's plain pairwise
distance (no broadphase, no bounds, no culling), and limits are checked by finite
differences of uniformly re-sampled positions.
"""
import coal
import numpy as np
from snake_description import frame_poses


def _geometry(o):
    if o.kind == 'sphere':
        return coal.Sphere(float(o.dims[0]))
    if o.kind == 'box':
        return coal.Box(*(float(v) for v in o.dims))
    if o.kind == 'cylinder':
        return coal.Cylinder(float(o.dims[0]), float(o.dims[1]))
    verts = coal.StdVec_Vec3s()
    for v in o.vertices:
        verts.append(np.array(v, dtype=float))
    tris = coal.StdVec_Triangle()
    for f in o.faces:
        tris.append(coal.Triangle(*(int(i) for i in f)))
    return coal.Convex(verts, tris)


def min_clearance(model, Q, obstacles):
    """
    Return the smallest capsule-obstacle distance of each configuration and where.

    (distance (K,), pairs) with distance[k] the smallest capsule-obstacle distance of configuration
    k (m) and pairs[k] = (link index, obstacle index) where it occurs.
    """
    Q = np.atleast_2d(Q)
    if not obstacles:
        return np.full(len(Q), np.inf), [(-1, -1)] * len(Q)
    geoms = [_geometry(o) for o in obstacles]
    poses = [coal.Transform3s(o.pose[:3, :3], o.pose[:3, 3]) for o in obstacles]
    P = frame_poses(model, Q)[..., :3, 3]
    # each link's capsule frame (z along the link, centred on it) for all configurations at
    # once: numpy's per-call overhead on 3-vectors (np.cross) was 60 % of this check's time
    a, b = P[:, :-1], P[:, 1:]
    length = np.linalg.norm(b - a, axis=-1)
    u = (b - a) / length[..., None]
    helper = np.where((np.abs(u[..., 0]) < 0.9)[..., None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    x = np.cross(u, helper)
    x /= np.linalg.norm(x, axis=-1)[..., None]
    R = np.stack([x, np.cross(u, x), u], axis=-1)       # columns x, y, z of each frame
    centre = 0.5 * (a + b)
    req = coal.DistanceRequest()
    req.gjk_tolerance = 1e-9
    out, where = np.empty(len(Q)), []
    for k in range(len(Q)):
        best, pair = np.inf, (-1, -1)
        for i in range(model.n_joints):
            T = coal.Transform3s(R[k, i], centre[k, i])
            capsule = coal.Capsule(model.link_radius, float(length[k, i]))
            for j, g in enumerate(geoms):
                d = coal.distance(capsule, T, g, poses[j], req, coal.DistanceResult())
                if d < best:
                    best, pair = d, (i, j)
        out[k] = best
        where.append(pair)
    return out, where


def check_limits(model, trajectory, dt):
    """
    Assert position, velocity and acceleration limits from finite differences.

    Assert position, velocity and acceleration limits from finite differences of the positions
    re-sampled every dt s (average speed / second difference over a window can never exceed the
    true peak, so no tolerance beyond rounding is needed).
    """
    t = np.arange(0.0, trajectory.duration + dt, dt)
    q, _, _ = trajectory.evaluate(t)
    assert np.all(q >= model.lower - 1e-12) and np.all(q <= model.upper + 1e-12)
    v = np.abs(np.diff(q, axis=0)) / dt
    a = np.abs(q[2:] - 2 * q[1:-1] + q[:-2]) / dt ** 2
    assert np.all(v <= model.velocity_limit * (1 + 1e-9) + 1e-12), (v / model.velocity_limit).max()
    assert np.all(a <= model.acceleration_limit * (1 + 1e-9) + 1e-9), \
        (a / model.acceleration_limit).max()
    return (v / model.velocity_limit).max(), (a / model.acceleration_limit).max()
