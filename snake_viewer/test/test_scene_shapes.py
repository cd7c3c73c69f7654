"""The viewer's ROS-free geometry: marker solids, clearance shells, framing, tip path."""
import numpy as np
import pytest
from snake_description import default_model
from snake_description.kinematics import tip_position
from snake_description.urdf import generate_urdf
from snake_msgs_bridge.markers import MarkerSpec
from snake_msgs_bridge.urdf_kinematics import parse_urdf
from snake_viewer.scene_shapes import frame_robot, margin_shell, marker_solid, tip_link, tip_path


def box_distance(p, half):
    """Distance of points p (N, 3) from an axis-aligned box of half extents at the origin."""
    return np.linalg.norm(np.maximum(np.abs(p) - half, 0.0), axis=1)


@pytest.mark.parametrize('kind, scale', [('sphere', (0.01, 0.01, 0.01)), ('box', (0.01, 0.02,
                                                                                  0.005)),
                                         ('cylinder', (0.008, 0.008, 0.03))])
def test_marker_solids_and_shells(kind, scale):
    spec = MarkerSpec('s', 1, kind=kind, scale=np.array(scale))
    solid = marker_solid(spec, np.eye(4))
    shell = margin_shell(solid, 0.002)
    if kind == 'sphere':
        assert solid.size == (0.005,) and shell.size == (0.007,)
        return
    assert shell.kind == 'mesh'
    v = shell.vertices
    if kind == 'box':
        d = box_distance(v, np.array(scale) / 2)
        assert np.abs(d - 0.002).max() <= 1e-12
    else:
        r, h = scale[0] / 2, scale[2] / 2
        radial = np.maximum(np.hypot(v[:, 0], v[:, 1]) - r, 0.0)
        d = np.hypot(radial, np.maximum(np.abs(v[:, 2]) - h, 0.0))
    assert d.max() <= 0.002 + 1e-12 and d.min() >= 0.002 * 0.93     # 32-gon rims: within 7 %


def test_mesh_marker_keeps_its_triangles():
    tet = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 0], [0, 0, 1], [1, 0, 0],
                    [0, 0, 0], [0, 1, 0], [0, 0, 1], [1, 0, 0], [0, 0, 1], [0, 1,
                                                                            0]], float) * 0.01
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.0, 0.0]
    solid = marker_solid(MarkerSpec('m', 2, kind='mesh', points=tet), T)
    assert solid.faces.shape == (4, 3) and np.allclose(solid.pose[:3, 3], [0.1, 0, 0])
    assert margin_shell(solid, 0.001).kind == 'mesh'


def test_tip_path_and_framing_of_the_snake():
    model = default_model()
    robot = parse_urdf(generate_urdf(model))
    assert tip_link(robot) == 'link_6'
    rng = np.random.default_rng(1)
    Q = rng.uniform(model.lower, model.upper, size=(20, 6))
    path = tip_path(robot, model.joint_names, Q, 'link_6')
    R = model.world_R_base
    assert np.abs(path - (tip_position(model, Q) @ R.T + model.mount_xyz)).max() <= 1e-12
    f = frame_robot(robot)
    assert 0.05 < f.size < 1.0 and f.near < f.size / 100
    assert np.linalg.norm(f.position - f.look_at) > f.size
