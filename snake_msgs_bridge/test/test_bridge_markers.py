"""Marker <-> MarkerSpec without rclpy.init: RViz scale conventions, round trips, rejections."""
import math

from geometry_msgs.msg import Point
import numpy as np
import pytest
from snake_msgs_bridge.errors import MessageError
from snake_msgs_bridge.markers import (ADD, DELETE, DELETEALL, marker_array_to_specs,
                                       marker_to_spec, MarkerSpec, spec_to_marker,
                                       specs_to_marker_array)
from visualization_msgs.msg import Marker, MarkerArray

FRAME = 'base_link'


def _pose(yaw=0.3, xyz=(0.1, -0.02, 0.15)):
    T = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = xyz
    return T


def _marker(mtype, scale, frame=FRAME, action=Marker.ADD, points=()):
    m = Marker(type=mtype, action=action, ns='obst', id=7)
    m.header.frame_id = frame
    m.pose.orientation.w = 1.0
    m.scale.x, m.scale.y, m.scale.z = scale
    m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in points]
    return m


TETRA = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
TETRA_TRIS = TETRA[[0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3]]


def test_sphere_scale_is_the_diameter():
    # An RViz sphere of scale 0.02 has radius 0.01: the spec keeps RViz's full extent.
    spec = marker_to_spec(_marker(Marker.SPHERE, (0.02, 0.02, 0.02)), FRAME)
    assert spec.kind == 'sphere' and spec.action == ADD
    np.testing.assert_array_equal(spec.scale, [0.02, 0.02, 0.02])
    assert spec_to_marker(spec, 0, FRAME).scale.x == 0.02


@pytest.mark.parametrize('mtype, kind, scale', [
    (Marker.CUBE, 'box', (0.01, 0.02, 0.03)),
    (Marker.CYLINDER, 'cylinder', (0.016, 0.016, 0.05)),
])
def test_box_and_cylinder_round_trip(mtype, kind, scale):
    spec = MarkerSpec(ns='scene', id=3, kind=kind, scale=np.array(scale), pose=_pose(),
                      color=(0.1, 0.2, 0.3, 0.4), text='liver')
    m = spec_to_marker(spec, 5_000_000_001, FRAME)
    assert m.type == mtype and m.action == Marker.ADD and m.header.frame_id == FRAME
    assert (m.scale.x, m.scale.y, m.scale.z) == scale
    back = marker_to_spec(m, FRAME)
    assert (back.ns, back.id, back.kind, back.text) == ('scene', 3, kind, 'liver')
    np.testing.assert_allclose(back.pose, spec.pose, atol=1e-12)
    np.testing.assert_allclose(back.color, spec.color, atol=1e-6)


def test_mesh_points_are_scaled_like_rviz():
    m = _marker(Marker.TRIANGLE_LIST, (0.01, 0.02, 0.03), points=TETRA_TRIS)
    spec = marker_to_spec(m, FRAME)
    assert spec.kind == 'mesh' and spec.points.shape == (12, 3)
    np.testing.assert_allclose(spec.points, TETRA_TRIS * [0.01, 0.02, 0.03])
    np.testing.assert_array_equal(spec.scale, [1, 1, 1])
    again = marker_to_spec(spec_to_marker(spec, 0, FRAME), FRAME)
    np.testing.assert_allclose(again.points, spec.points, atol=1e-15)


def test_deletions_need_only_their_key():
    d = marker_to_spec(_marker(Marker.SPHERE, (0, 0, 0), frame='elsewhere', action=Marker.DELETE),
                       FRAME)
    assert (d.action, d.ns, d.id) == (DELETE, 'obst', 7)
    assert marker_to_spec(
        _marker(0, (0, 0, 0), frame='', action=Marker.DELETEALL), FRAME).action == DELETEALL


@pytest.mark.parametrize('marker, reason', [
    (_marker(Marker.ARROW, (0.1, 0.1, 0.1)), 'unknown_type'),
    (_marker(Marker.TEXT_VIEW_FACING, (0.1, 0.1, 0.1)), 'unknown_type'),
    (_marker(Marker.SPHERE, (0.0, 0.0, 0.0)), 'bad_size'),
    (_marker(Marker.CUBE, (0.01, -0.01, 0.01)), 'bad_size'),
    (_marker(Marker.CUBE, (0.01, float('nan'), 0.01)), 'bad_size'),
    (_marker(Marker.CYLINDER, (0.01, 0.01, float('inf'))), 'bad_size'),
    (_marker(Marker.SPHERE, (0.01, 0.02, 0.01)), 'bad_size'),
    (_marker(Marker.CYLINDER, (0.01, 0.02, 0.05)), 'bad_size'),
    (_marker(Marker.CUBE, (0.01, 0.01, 0.01), frame='world'), 'wrong_frame'),
    (_marker(Marker.CUBE, (0.01, 0.01, 0.01), frame=''), 'wrong_frame'),
    (_marker(Marker.CUBE, (0.01, 0.01, 0.01), action=1), 'unknown_action'),
    (_marker(Marker.TRIANGLE_LIST, (1, 1, 1), points=TETRA_TRIS[:10]), 'bad_mesh'),
    (_marker(Marker.TRIANGLE_LIST, (1, 1, 1), points=TETRA_TRIS[:9]), 'bad_mesh'),
])
def test_bad_markers_raise_with_reason_and_name_the_marker(marker, reason):
    with pytest.raises(MessageError) as err:
        marker_to_spec(marker, FRAME)
    assert err.value.reason == reason
    assert "'obst'/7" in str(err.value)


def test_non_finite_pose_is_rejected():
    m = _marker(Marker.CUBE, (0.01, 0.01, 0.01))
    m.pose.position.x = float('nan')
    with pytest.raises(MessageError) as err:
        marker_to_spec(m, FRAME)
    assert err.value.reason == 'non_finite'
    m = _marker(Marker.CUBE, (0.01, 0.01, 0.01))
    m.pose.orientation.w = 0.0
    with pytest.raises(MessageError) as err:
        marker_to_spec(m, FRAME)
    assert err.value.reason == 'bad_orientation'


def test_array_applies_the_good_markers_and_reports_the_bad_ones():
    good = _marker(Marker.SPHERE, (0.02, 0.02, 0.02))
    bad = _marker(Marker.CUBE, (0.0, 0.01, 0.01))
    bad.id = 9
    specs, rejected = marker_array_to_specs(MarkerArray(markers=[good, bad, good]), FRAME)
    assert len(specs) == 2 and all(s.kind == 'sphere' for s in specs)
    assert [
        (r.index, r.ns, r.id, r.error.reason) for r in rejected] == [(1, 'obst', 9, 'bad_size')]


def test_full_set_array_leads_with_deleteall():
    spec = MarkerSpec(ns='scene', id=1, kind='box', scale=np.array([0.01, 0.01, 0.01]))
    arr = specs_to_marker_array([spec], 0, FRAME, clear_first=True)
    assert [m.action for m in arr.markers] == [Marker.DELETEALL, Marker.ADD]
