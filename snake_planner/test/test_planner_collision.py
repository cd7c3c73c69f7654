"""
Collision core against independent references.

Dense sampling of every link segment with closed-form point distances (sphere, box, cylinder), a
plain coal pair loop on the description's own FK (meshes), and 10x-dense sampling of swept motions.
"""
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from snake_description import default_model, frame_poses
from snake_planner.collision import clearance, CollisionWorld, link_segments
from snake_planner.obstacles import Obstacle, pose_from_xyz_rpy

MODEL = default_model()
R_LINK = MODEL.link_radius
TETRA_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float) * 0.03
TETRA_F = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]

OBSTACLES = (
    Obstacle(1, 'sphere', pose_from_xyz_rpy([0.2, 0.05, 0.12]), dims=[0.01]),
    Obstacle(2, 'box', pose_from_xyz_rpy([0.15, -0.05, 0.2], [0.3, 0.2, 0.1]),
             dims=[0.02, 0.03, 0.01]),
    Obstacle(3, 'cylinder', pose_from_xyz_rpy([0.25, 0.0, 0.05], [1.0, 0.0, 0.0]),
             dims=[0.008, 0.05]),
)


def _random_q(k, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(MODEL.lower, MODEL.upper, (k, MODEL.n_joints))
    q[:, 2:] *= 0.6
    return q


def _point_distance(o, pts):
    """Closed-form distance (m) from points (N, 3) in base_link to a primitive."""
    local = (pts - o.pose[:3, 3]) @ o.pose[:3, :3]
    if o.kind == 'sphere':
        return np.linalg.norm(local, axis=1) - o.dims[0]
    if o.kind == 'box':
        out = np.maximum(np.abs(local) - o.dims / 2, 0.0)
        inside = np.min(o.dims / 2 - np.abs(local), axis=1)
        return np.where(np.all(np.abs(local) <= o.dims / 2, axis=1), -inside,
                        np.linalg.norm(out, axis=1))
    r, half = o.dims[0], o.dims[1] / 2
    radial = np.hypot(local[:, 0], local[:, 1]) - r
    axial = np.abs(local[:, 2]) - half
    return np.hypot(np.maximum(radial, 0), np.maximum(axial, 0)) + np.minimum(np.maximum(radial,
                                                                                         axial), 0)


def _dense_clearance(q, obstacles, n=4001):
    """Independent: FK by snake_description (4x4 DH products), 4001 points per link."""
    P = frame_poses(MODEL, q)[:, :3, 3]
    s = np.linspace(0, 1, n)[:, None]
    best = np.inf
    for i in range(MODEL.n_joints):
        pts = P[i] + s * (P[i + 1] - P[i])
        for o in obstacles:
            best = min(best, float(np.min(_point_distance(o, pts))) - R_LINK)
    return best


def test_link_segments_match_the_description_fk():
    Q = _random_q(50)
    A, B = link_segments(MODEL, Q)
    P = frame_poses(MODEL, Q)[..., :3, 3]
    np.testing.assert_allclose(A, P[:, :-1], atol=1e-14)
    np.testing.assert_allclose(B, P[:, 1:], atol=1e-14)


def test_clearance_matches_dense_closed_form_sampling():
    Q = _random_q(60, seed=1)
    res = CollisionWorld(MODEL, OBSTACLES).clearance(Q)
    for k in range(len(Q)):
        ref = _dense_clearance(Q[k], OBSTACLES)
        if ref > 0:
            # dense sampling overestimates by at most the half spacing squared over the distance
            assert res.distance[k] <= ref + 1e-9 and res.distance[k] >= ref - 1e-6, k
        else:
            assert res.distance[k] <= 1e-9, k
    # which link and obstacle: recompute that pair alone
    for k in range(5):
        o = OBSTACLES[res.obstacle[k]]
        P = frame_poses(MODEL, Q[k])[:, :3, 3]
        i = res.link[k]
        pts = P[i] + np.linspace(0, 1, 4001)[:, None] * (P[i + 1] - P[i])
        assert abs(np.min(_point_distance(o, pts)) - R_LINK - res.distance[k]) < 1e-6


def test_mesh_clearance_matches_a_plain_coal_loop():
    import coal
    mesh = Obstacle(4, 'mesh', pose_from_xyz_rpy([0.1, 0.1, 0.15], [0, 0.5, 0]), vertices=TETRA_V,
                    faces=TETRA_F)
    verts = coal.StdVec_Vec3s()
    for v in TETRA_V:
        verts.append(v)
    tris = coal.StdVec_Triangle()
    for f in TETRA_F:
        tris.append(coal.Triangle(*f))
    geom = coal.Convex(verts, tris)
    Q = _random_q(200, seed=2)
    res = clearance(MODEL, Q, [mesh])
    P = frame_poses(MODEL, Q)[..., :3, 3]
    for k in range(len(Q)):
        best = np.inf
        for i in range(MODEL.n_joints):
            a, b = P[k, i], P[k, i + 1]
            u = (b - a) / np.linalg.norm(b - a)
            x = np.cross(u, [1.0, 0, 0] if abs(u[0]) < 0.9 else [0, 1.0, 0])
            x /= np.linalg.norm(x)
            T1 = coal.Transform3s(np.column_stack([x, np.cross(u, x), u]), (a + b) / 2)
            T2 = coal.Transform3s(mesh.pose[:3, :3], mesh.pose[:3, 3])
            req = coal.DistanceRequest()
            req.gjk_tolerance = 1e-9
            d = coal.distance(coal.Capsule(
                R_LINK, float(np.linalg.norm(b - a))), T1, geom, T2, req,
                              coal.DistanceResult())
            best = min(best, d)
        if best > 0:
            assert abs(res.distance[k] - best) < 1e-8, k
        else:
            assert res.distance[k] <= 1e-9


def test_single_configuration_path_matches_the_batch():
    world = CollisionWorld(MODEL, OBSTACLES)
    Q = _random_q(40, seed=3)
    batch = world.clearance(Q)
    for k in range(len(Q)):
        one = world.clearance(Q[k])
        assert one.distance[0] == pytest.approx(batch.distance[k], abs=1e-12)
        # neighbouring links tie when the nearest point is the joint they share
        assert one.obstacle[0] == batch.obstacle[k] and abs(one.link[0] - batch.link[k]) <= 1


def test_no_obstacles_and_cap():
    Q = _random_q(4)
    res = clearance(MODEL, Q, [])
    assert np.all(np.isinf(res.distance)) and np.all(res.link == -1) and np.all(res.obstacle == -1)
    world = CollisionWorld(MODEL, OBSTACLES)
    exact = world.clearance(Q).distance
    capped = world.clearance(Q, cap=0.01).distance
    below = exact < 0.01
    np.testing.assert_allclose(capped[below], exact[below], atol=1e-12)
    assert (np.all(capped[~below] >= 0.01 - 1e-12)
            and np.all(capped[~below] <= exact[~below] + 1e-12))


def _crossing_case():
    """Two clear configurations whose straight motion sweeps the tip through a sphere."""
    qa = np.array([0.0, -0.4, 0.3, 0.2, 0.2, 0.2])
    qb = np.array([0.0, 0.4, 0.3, 0.2, 0.2, 0.2])
    mid = frame_poses(MODEL, 0.5 * (qa + qb))[-1, :3, 3]
    return qa, qb, Obstacle(9, 'sphere', pose_from_xyz_rpy(mid), dims=[0.004])


def test_sweep_detects_a_collision_between_clear_endpoints():
    qa, qb, ball = _crossing_case()
    world = CollisionWorld(MODEL, [ball])
    ends = world.clearance(np.stack([qa, qb])).distance
    assert np.all(ends > 0.02)
    sweep = world.sweep(qa, qb)
    assert (not sweep.ok and sweep.distance < world.margin and sweep.link == 5
            and 0.3 < sweep.s < 0.7)


@pytest.mark.parametrize('radius', [0.004, 0.02])
def test_sweep_ok_is_confirmed_by_dense_sampling(radius):
    qa, qb, ball = _crossing_case()
    # move the ball off the path: the sweep must prove the motion, and 10x-dense samples agree
    pose = ball.pose.copy()
    pose[2, 3] += 0.05 + radius
    world = CollisionWorld(MODEL, [Obstacle(9, 'sphere', pose, dims=[radius])])
    sweep = world.sweep(qa, qb)
    assert sweep.ok
    s = np.linspace(0, 1, 10 * sweep.samples)
    dense = np.array([_dense_clearance(qa + v * (qb - qa), world.obstacles, n=401) for v in s])
    assert dense.min() >= world.margin - 1e-6
    assert sweep.distance >= dense.min() - 1e-6


@settings(max_examples=60, deadline=None)
@given(kind=st.sampled_from(['sphere', 'box', 'cylinder', 'mesh']),
       xyz=st.tuples(*[st.floats(-0.25, 0.35)] * 3), rpy=st.tuples(*[st.floats(-3.1, 3.1)] * 3),
       size=st.tuples(*[st.floats(0.002, 0.06)] * 3), seed=st.integers(0, 2 ** 16))
def test_clearance_equals_a_plain_pair_loop_for_random_obstacles(kind, xyz, rpy, size, seed):
    from planner_checks import min_clearance
    pose = pose_from_xyz_rpy(xyz, rpy)
    if kind == 'mesh':
        o = Obstacle(1, kind, pose, vertices=TETRA_V * np.array(size) / 0.03, faces=TETRA_F)
    else:
        o = Obstacle(1, kind, pose,
                     dims={'sphere': size[:1], 'box': size, 'cylinder': size[:2]}[kind])
    Q = _random_q(20, seed=seed)
    ours = clearance(MODEL, Q, [o])
    ref, _ = min_clearance(MODEL, Q, [o])
    outside = ref > 1e-9
    np.testing.assert_allclose(ours.distance[outside], ref[outside], atol=1e-8)
    assert np.all(ours.distance[~outside] <= 1e-8)
