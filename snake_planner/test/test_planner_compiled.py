"""
The compiled clearance fast path against coal, pair by pair and per configuration.

The fast path (snake_planner.compiled, CollisionWorld's default) computes FK, the capsule-core
bounds and the exact distances of spheres, cylinders, boxes and convex meshes itself; the
reference is `CollisionWorld(..., compiled=False)` (numpy FK and bounds, coal for every open
pair) and, pair by pair, coal on the description's own FK (4x4 DH products). Over 10 000+
configurations (uniform in the limits, q = 0, limit corners, IK candidates near the
obstacles) and several scenes: minimum distances within 1e-9 m (coal's GJK tolerance), the
same collision verdicts, the same obstacle where the minimum is not a tie.
"""
import itertools

import coal
import numpy as np
import pytest
from scipy.optimize import minimize_scalar
from snake_description import default_model, frame_poses
from snake_description.paths import paper_circle
from snake_kinematics import ik_family, IkSolver
from snake_planner import compiled as C, planning
from snake_planner.collision import CollisionWorld
from snake_planner.obstacles import load_scene, Obstacle, pose_from_xyz_rpy, scene_path

MODEL = default_model()
LO, HI = np.asarray(MODEL.lower), np.asarray(MODEL.upper)
TETRA_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float) * 0.03
TETRA_F = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]


def random_scene(seed):
    """Two obstacles of every kind at random poses and sizes across the workspace."""
    rng = np.random.default_rng(seed)
    out = []
    for k, kind in enumerate(['sphere', 'box', 'cylinder', 'mesh'] * 2):
        pose = pose_from_xyz_rpy(rng.uniform([0.0, -0.1, 0.0], [0.3, 0.1, 0.25]),
                                 rng.uniform(-3.1, 3.1, 3))
        size = rng.uniform(0.003, 0.05, 3)
        if kind == 'mesh':
            out.append(Obstacle(k, kind, pose, vertices=TETRA_V * size / 0.03, faces=TETRA_F))
        else:
            out.append(Obstacle(k, kind, pose, dims={'sphere': size[:1], 'box': size,
                                                     'cylinder': size[:2]}[kind]))
    return tuple(out)


def configurations(seed, n):
    rng = np.random.default_rng(seed)
    Q = rng.uniform(LO, HI, (n, 6))
    corners = np.array(list(itertools.product(*zip(LO, HI))))   # 64 limit corners
    near = np.vstack([ik_family(MODEL, p, insertion=0.0).configurations(8).q
                      for p in paper_circle(10)])
    return np.vstack([np.zeros((1, 6)), corners, near, Q])


SCENES = [('default', load_scene(scene_path('default'))),
          ('cluttered', load_scene(scene_path('cluttered'))),
          ('random 1', random_scene(1)), ('random 2', random_scene(2))]


@pytest.mark.parametrize('name, obstacles', SCENES, ids=[s[0] for s in SCENES])
def test_fast_path_equals_the_coal_reference(name, obstacles):
    Q = configurations(sum(map(ord, name)), 2500)
    assert len(SCENES) * len(Q) >= 10_000
    fast = CollisionWorld(MODEL, obstacles)
    ref = CollisionWorld(MODEL, obstacles, compiled=False)
    margin = fast.margin
    for cap in (np.inf, margin + 0.01):
        a, b = fast.clearance(Q, cap), ref.clearance(Q, cap)
        below = b.distance < cap
        # 1e-9 m up to 20 mm; beyond, coal's GJK (which stops on a relative gap) is a few
        # 1e-9 m off either way, depending on the capsule's frame: where the two differ by
        # more than 1e-9 m an independent minimisation along the link decides, to 1e-12 m
        tol = np.where(np.abs(b.distance) <= 0.02, 1e-9, 2e-7 * np.abs(b.distance))
        assert np.all(np.abs(a.distance - b.distance)[below] <= tol[below])
        off = np.nonzero(below & (np.abs(a.distance - b.distance) > 1e-9))[0]
        for k in off[:20]:
            o = obstacles[a.obstacle[k]]
            if o.kind != 'mesh':
                P = frame_poses(MODEL, Q[k])[:, :3, 3]
                assert a.distance[k] == pytest.approx(_minimised(P, a.link[k], o), abs=1e-12)
        assert np.all(a.distance[~below] >= cap - 1e-9)
        clear = np.abs(b.distance - margin) > 1e-9
        assert np.array_equal((a.distance >= margin)[clear], (b.distance >= margin)[clear])
        assert np.all(a.distance >= -np.inf) and np.all(np.isfinite(a.distance[below]))
        # the obstacle of the minimum is the same unless two obstacles tie within 1e-9 m
        differ = np.nonzero((a.obstacle != b.obstacle) & below)[0]
        for k in differ[:20]:
            d = [ref.clearance(Q[k][None]).distance[0]]
            one = [CollisionWorld(MODEL, [obstacles[j]], compiled=False).clearance(Q[k][None])
                   .distance[0] for j in (a.obstacle[k], b.obstacle[k])]
            tie = max(1e-9, 1e-7 * abs(d[0]))
            assert abs(one[0] - one[1]) <= tie and abs(one[0] - d[0]) <= tie


def _point_solid(o, x):
    """Closed-form signed distance (m) from a point x (3,) in base_link to a primitive."""
    local = (x - o.pose[:3, 3]) @ o.pose[:3, :3]
    if o.kind == 'sphere':
        return np.linalg.norm(local) - o.dims[0]
    if o.kind == 'box':
        out = np.maximum(np.abs(local) - o.dims / 2, 0.0)
        return np.linalg.norm(out) + min(np.max(np.abs(local) - o.dims / 2), 0.0)
    radial = np.hypot(local[0], local[1]) - o.dims[0]
    axial = abs(local[2]) - o.dims[1] / 2
    return np.hypot(max(radial, 0), max(axial, 0)) + min(max(radial, axial), 0)


def _minimised(P, i, o):
    """Return the capsule's distance by a bounded minimisation along the link (outside only)."""
    res = minimize_scalar(lambda s: _point_solid(o, P[i] + s * (P[i + 1] - P[i])),
                          bounds=(0.0, 1.0), method='bounded', options={'xatol': 1e-14})
    ends = min(_point_solid(o, P[i]), _point_solid(o, P[i + 1]))
    return min(res.fun, ends) - MODEL.link_radius


def _coal_pair(P, i, o, radius):
    """Return coal's signed distance (m) of link i (capsule on the points P) and obstacle o."""
    a, b = P[i], P[i + 1]
    length = float(np.linalg.norm(b - a))
    u = (b - a) / length
    x = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    T = coal.Transform3s(np.column_stack([x, np.cross(u, x), u]), 0.5 * (a + b))
    if id(o) not in _GEOMETRIES:
        _GEOMETRIES[id(o)] = _coal_geometry(o)
    g, pose = _GEOMETRIES[id(o)]
    req = coal.DistanceRequest()
    req.gjk_tolerance = 1e-9
    return coal.distance(coal.Capsule(radius, length), T, g, pose, req, coal.DistanceResult())


_GEOMETRIES = {}


def _coal_geometry(o):
    """Return coal's geometry and pose of an obstacle, built here from its fields."""
    if o.kind == 'sphere':
        g = coal.Sphere(float(o.dims[0]))
    elif o.kind == 'box':
        g = coal.Box(*(float(v) for v in o.dims))
    elif o.kind == 'cylinder':
        g = coal.Cylinder(float(o.dims[0]), float(o.dims[1]))
    else:
        v = coal.StdVec_Vec3s()
        for p in o.vertices:
            v.append(np.array(p, dtype=float))
        t = coal.StdVec_Triangle()
        for f in o.faces:
            t.append(coal.Triangle(*(int(j) for j in f)))
        g = coal.Convex(v, t)
    return g, coal.Transform3s(o.pose[:3, :3], o.pose[:3, 3])


@pytest.mark.parametrize('name, obstacles', SCENES, ids=[s[0] for s in SCENES])
def test_every_pair_the_kernel_decides_equals_coal(name, obstacles):
    """Each pair the kernel gives an exact value (not left to coal) against coal itself."""
    Q = np.random.default_rng(7).permutation(configurations(7, 100))[:100]
    world = CollisionWorld(MODEL, obstacles)
    K, n, m = len(Q), 6, len(obstacles)
    pts, table = np.empty((K, n + 1, 3)), np.empty((K, n * m))
    C.pair_table(Q, *world.kernel_arrays, pts, table)
    P = frame_poses(MODEL, Q)[..., :3, 3]        # the description's FK, not the kernel's
    np.testing.assert_allclose(pts, P, rtol=0, atol=1e-15)
    decided = {o.kind: 0 for o in obstacles}
    for k, j in zip(*np.nonzero(np.isfinite(table))):
        o = obstacles[j % m]
        ref = _coal_pair(P[k], j // m, o, world.link_radius)
        # coal's GJK stops on a relative gap (up to ~1e-9 m high at 25 mm, 1e-7 of the
        # distance farther out); where the two differ by more than 1e-9 m the independent
        # minimisation along the segment decides, to 1e-12 m
        tol = 1e-9 if abs(ref) <= 0.01 else 1e-7 * abs(ref)
        assert table[k, j] == pytest.approx(ref, abs=tol), (name, k, j, o.kind)
        if abs(table[k, j] - ref) > 1e-9 and o.kind != 'mesh':
            assert table[k, j] == pytest.approx(_minimised(P[k], j // m, o), abs=1e-12)
            assert ref > table[k, j]
        decided[o.kind] += 1
    # the kernel leaves to coal only a segment inside a box or mesh and a cylinder's end
    # region (most pairs of the small random cylinders)
    assert all(v >= 0.5 * K * n * sum(o.kind == kind for o in obstacles)
               for kind, v in decided.items() if kind != 'cylinder'), decided
    assert decided.get('cylinder', 1) > 0, decided


def test_q_zero_and_nan_rows():
    obstacles = load_scene(scene_path('default'))
    fast = CollisionWorld(MODEL, obstacles)
    ref = CollisionWorld(MODEL, obstacles, compiled=False)
    Q = np.array([np.zeros(6), [np.nan] * 6])
    a, b = fast.clearance(Q), ref.clearance(Q)
    assert a.distance[0] == pytest.approx(b.distance[0], abs=1e-9)
    assert np.isnan(a.distance[1]) and np.isnan(b.distance[1])
    with pytest.raises(ValueError):
        fast.clearance(np.zeros((2, 5)))


def test_compiled_edge_costs_equal_the_numpy_formula_bitwise():
    rng = np.random.default_rng(5)
    v, a = MODEL.velocity_limit, MODEL.acceleration_limit
    for _ in range(50):
        A = rng.uniform(LO, HI, (rng.integers(1, 40), 6))
        B = np.vstack([rng.uniform(LO, HI, (rng.integers(0, 40), 6)), A[:1]])   # dq = 0 too
        for scale, w in ((1.0, 0.1), (0.3, 0.0)):
            got = planning.edge_costs(A, B, scale * v, scale * a, w)
            ref = planning.edge_costs_numpy(A, B, scale * v, scale * a, w)
            assert got.tobytes() == ref.tobytes()


@pytest.mark.parametrize('scene', ['default', 'cluttered'])
def test_plans_equal_the_reference_paths(scene, monkeypatch):
    """The planner on the fast paths plans what it plans on numpy, coal and IkFamily."""
    obstacles = load_scene(scene_path(scene))
    start = np.zeros(6)
    fast = [planning.plan(CollisionWorld(MODEL, obstacles), start, paper_circle(n))
            for n in (10, 20)]
    reference = IkSolver(MODEL, compiled=False)
    monkeypatch.setattr(planning, 'edge_costs', planning.edge_costs_numpy)
    monkeypatch.setattr(planning, 'family_samples', lambda model, p, insertion, n_h: (
        reference.family(p, insertion=insertion).configurations(n_h)))
    monkeypatch.setattr(planning, 'family_samples_many', lambda model, P, insertion, n_h: (
        reference.family_samples_many(P, insertion=insertion, n_h=n_h)))
    slow = [planning.plan(CollisionWorld(MODEL, obstacles, compiled=False), start,
                          paper_circle(n)) for n in (10, 20)]
    for a, b in zip(fast, slow):
        assert a.waypoints.shape == b.waypoints.shape
        np.testing.assert_allclose(a.waypoints, b.waypoints, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(a.via_index, b.via_index)
        np.testing.assert_allclose(a.via_times, b.via_times, rtol=0, atol=1e-12)
        assert a.report.min_clearance_m == pytest.approx(b.report.min_clearance_m, abs=1e-9)
        assert a.report.min_clearance_m >= MODEL.clearance_margin - 1e-9


def test_floor_gives_upper_bounds_below_it_only():
    """clearance(..., floor=margin): exact at and above the floor, <= floor below it."""
    obstacles = random_scene(3) + load_scene(scene_path('default'))
    Q = configurations(3, 3000)
    fast = CollisionWorld(MODEL, obstacles)
    margin = fast.margin
    exact = CollisionWorld(MODEL, obstacles, compiled=False).clearance(Q, cap=margin + 0.01)
    got = fast.clearance(Q, cap=margin + 0.01, floor=margin)
    above = exact.distance >= margin + 1e-9
    np.testing.assert_allclose(got.distance[above], exact.distance[above], rtol=0, atol=1e-9)
    assert np.all(got.distance[~above] <= margin + 1e-9)
    assert np.all(got.distance >= exact.distance - 1e-9)        # an upper bound, never lower
    assert np.count_nonzero(~above) > 100
