"""Obstacle value type, scenes, core-segment bounds and marker conversion (no rclpy.init)."""
import numpy as np
import pytest
from snake_msgs_bridge.errors import MessageError
from snake_msgs_bridge.markers import marker_to_spec, spec_to_marker
from snake_planner.collision import segment_distances
from snake_planner.obstacle_markers import apply_specs, obstacle_to_spec, spec_to_obstacle
from snake_planner.obstacles import (load_scene, Obstacle, ObstacleError, ObstacleSet,
                                     pose_from_xyz_rpy, scene_path)
import yaml

TETRA_V = [[0, 0, 0], [0.02, 0, 0], [0, 0.02, 0], [0, 0, 0.02]]
TETRA_F = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]
POSE = pose_from_xyz_rpy([0.1, -0.05, 0.2], [0.4, -0.3, 1.1])
SOLIDS = [Obstacle(1, 'sphere', POSE, dims=[0.01]), Obstacle(2, 'box', POSE,
                                                             dims=[0.01, 0.04, 0.02]),
          Obstacle(3, 'cylinder', POSE, dims=[0.006, 0.05]),
          Obstacle(4, 'mesh', POSE, vertices=TETRA_V, faces=TETRA_F, name='node')]


def test_builtin_scenes_load():
    sizes = {name: len(load_scene(scene_path(name)))
             for name in ('default', 'empty', 'cluttered', 'impossible')}
    assert sizes == {'default': 5, 'empty': 0, 'cluttered': 10, 'impossible': 1}
    kinds = {o.kind for o in load_scene(scene_path('default'))}
    assert kinds == {'sphere', 'box', 'cylinder', 'mesh'}


@pytest.mark.parametrize('entry, reason', [
    ({'id': 1, 'type': 'cone', 'xyz': [0, 0, 0]}, 'unknown_type'),
    ({'id': 1, 'type': 'sphere', 'radius': 0.0, 'xyz': [0, 0, 0]}, 'bad_size'),
    ({'id': 1, 'type': 'box', 'size': [0.01, -0.01, 0.01], 'xyz': [0, 0, 0]}, 'bad_size'),
    ({'id': 1, 'type': 'cylinder', 'radius': 0.01, 'xyz': [0, 0, 0]}, 'bad_scene'),
    ({'id': 1, 'type': 'mesh', 'xyz': [0, 0, 0], 'vertices': TETRA_V + [[0.005, 0.005, 0.005]],
      'faces': TETRA_F + [[0, 1, 4]]}, 'not_convex'),
    ({'id': 1, 'type': 'mesh', 'xyz': [0, 0, 0], 'vertices': TETRA_V, 'faces': [[0, 1, 9]] * 4},
     'bad_mesh'),
])
def test_bad_scene_entries_raise_with_reason(tmp_path, entry, reason):
    path = tmp_path / 'scene.yaml'
    path.write_text(yaml.safe_dump({'frame': 'base_link', 'obstacles': [entry]}))
    with pytest.raises(ObstacleError) as err:
        load_scene(path)
    assert err.value.reason == reason


def test_scene_frame_and_duplicate_ids(tmp_path):
    path = tmp_path / 'scene.yaml'
    path.write_text(yaml.safe_dump({'frame': 'world', 'obstacles': []}))
    with pytest.raises(ObstacleError) as err:
        load_scene(path)
    assert err.value.reason == 'wrong_frame'
    ball = {'id': 3, 'type': 'sphere', 'radius': 0.01, 'xyz': [0, 0, 0]}
    path.write_text(yaml.safe_dump({'obstacles': [ball, ball]}))
    with pytest.raises(ObstacleError) as err:
        load_scene(path)
    assert err.value.reason == 'duplicate_id'


def _point_distance(o, x):
    local = (x - o.pose[:3, 3]) @ o.pose[:3, :3]
    if o.kind == 'sphere':
        return np.linalg.norm(local, axis=1) - o.dims[0]
    if o.kind == 'box':
        return np.linalg.norm(np.maximum(np.abs(local) - o.dims / 2, 0), axis=1)
    if o.kind == 'cylinder':
        radial = np.maximum(np.hypot(local[:, 0], local[:, 1]) - o.dims[0], 0)
        return np.hypot(radial, np.maximum(np.abs(local[:, 2]) - o.dims[1] / 2, 0))
    # convex mesh: coal's distance from a point-sized sphere (an independent library)
    import coal
    from snake_planner.collision import coal_geometry
    geom, pose = coal_geometry(o), coal.Transform3s(o.pose[:3, :3], o.pose[:3, 3])
    dot = coal.Sphere(1e-12)
    req = coal.DistanceRequest()
    req.gjk_tolerance = 1e-10
    return np.array([coal.distance(dot, coal.Transform3s(np.eye(3), p), geom, pose, req,
                                   coal.DistanceResult())
                     for p in x])


@pytest.mark.parametrize('solid', SOLIDS, ids=lambda o: o.kind)
def test_core_segment_brackets_the_true_distance(solid):
    a, b, R = solid.core()
    rng = np.random.default_rng(4)
    x = solid.pose[:3, 3] + rng.normal(0, 0.04, (3000, 3))
    s = np.clip(np.einsum('kj,j->k', x - a, b - a) / max(np.dot(b - a, b - a), 1e-30), 0, 1)
    to_core = np.linalg.norm(x - (a + s[:, None] * (b - a)), axis=1)
    true = _point_distance(solid, x)
    outside = true > 0
    assert np.all(to_core[outside] - R <= true[outside] + 1e-9)
    assert np.all(true <= to_core + 1e-9)


def test_segment_distances_against_dense_sampling():
    rng = np.random.default_rng(5)
    A, B = rng.normal(size=(8, 2, 3)), rng.normal(size=(8, 2, 3))
    C, D = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    D[0] = C[0]   # a point
    D[1] = C[1] + 1e-3 * (D[1] - C[1])   # a short segment
    D[2] = C[2] + (B[0, 0] - A[0, 0])   # parallel to one link
    d = segment_distances(A, B, C, D)
    u = np.linspace(0, 1, 301)[:, None]
    for k in range(8):
        for i in range(2):
            p = A[k, i] + u * (B[k, i] - A[k, i])
            for m in range(4):
                q = C[m] + u * (D[m] - C[m])
                ref = np.min(np.linalg.norm(p[:, None, :] - q[None, :, :], axis=2))
                # the grid minimum exceeds the true one by at most half a grid step on each
                tol = (np.linalg.norm(B[k, i] - A[k, i]) + np.linalg.norm(D[m] - C[m])) / 600
                assert ref - tol - 1e-12 <= d[k, i, m] <= ref + 1e-12, (k, i, m)


@pytest.mark.parametrize('solid', SOLIDS, ids=lambda o: o.kind)
def test_obstacle_marker_round_trip(solid):
    marker = spec_to_marker(obstacle_to_spec(solid), 0, 'base_link')
    back = spec_to_obstacle(marker_to_spec(marker, 'base_link'))
    assert back.key == solid.key and back.kind == solid.kind and back.name == solid.name
    np.testing.assert_allclose(back.pose, solid.pose, atol=1e-12)
    np.testing.assert_allclose(back.dims, solid.dims, atol=1e-15)
    if solid.kind == 'mesh':
        assert sorted(map(tuple, back.vertices)) == sorted(map(tuple, solid.vertices))
        a, b, R = back.core()
        a0, b0, R0 = solid.core()
        assert R == pytest.approx(R0) and np.allclose(a, a0)


def test_non_convex_marker_mesh_is_rejected_and_others_apply():
    bad = obstacle_to_spec(SOLIDS[3])
    pts = bad.points.copy()
    pts[0] = [0.005, 0.005, 0.005]   # a dent
    from dataclasses import replace
    specs = [replace(bad, points=pts), obstacle_to_spec(SOLIDS[0])]
    current = ObstacleSet()
    rejected = apply_specs(current, specs)
    assert len(rejected) == 1 and isinstance(rejected[0][2], MessageError)
    assert rejected[0][2].reason in ('not_convex', 'bad_mesh') and len(current) == 1


def test_a_scene_value_with_a_slash_is_a_path_whatever_its_suffix():
    from pathlib import Path
    assert scene_path('/etc/passwd') == Path('/etc/passwd')
    assert scene_path('scenes/mine') == Path('scenes/mine')
    assert scene_path('default').name == 'default.yaml' and scene_path('default').is_file()
