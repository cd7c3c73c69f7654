"""The generated URDF carries exactly the YAML's joints, limits and inertias."""
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from snake_description.model import default_model_path, load_model, model_from_dict
from snake_description.urdf import build_pinocchio_model, generate_urdf, link_name
import yaml

MODEL = load_model()


def test_model_matches_robot_md_by_hand():
    # The paper's Table 1 (docs/robot.md), typed independently of the YAML.
    assert MODEL.joint_names == ('insertion', 'plane', 'bend_1', 'bend_2', 'bend_3', 'bend_4')
    np.testing.assert_allclose(MODEL.lower, [0, -np.pi] + [-3 * np.pi / 4] * 4)
    np.testing.assert_allclose(MODEL.upper, [0.002, np.pi] + [3 * np.pi / 4] * 4)
    np.testing.assert_allclose(MODEL.dh_a, [0, 0.064, 0.064, 0.064, 0.064, 0.064])
    np.testing.assert_allclose(MODEL.masses * 1e3, [16.44, 20.07, 7.12, 7.12, 7.12, 7.93])
    np.testing.assert_allclose(MODEL.inertias[0] * 1e7, [[
        181.24, 0.39, 4.55], [0.39, 181.30, 1.20],
                                                         [4.55, 1.20, 9.58]])
    np.testing.assert_allclose(MODEL.coms[5] * 1e3, [0.40, 0.59, -35.97])
    np.testing.assert_allclose(MODEL.gravity_base, [0, -9.81, 0], atol=1e-12)
    assert MODEL.armature == pytest.approx([5.7e-9] * 6)


def test_urdf_has_exactly_the_six_actuated_joints_with_limits():
    root = ET.fromstring(generate_urdf(MODEL))
    moving = [j for j in root.iter('joint') if j.get('type') != 'fixed']
    assert [j.get('name') for j in moving] == list(MODEL.joint_names)
    assert [j.get('type') for j in moving] == ['prismatic'] + ['revolute'] * 5
    for j, joint in enumerate(moving):
        limit = joint.find('limit')
        assert float(limit.get('lower')) == MODEL.lower[j]
        assert float(limit.get('upper')) == MODEL.upper[j]
        assert float(limit.get('velocity')) == MODEL.velocity_limit[j]


def test_inertials_round_trip_through_urdf_and_pinocchio():
    root = ET.fromstring(generate_urdf(MODEL))
    links = {link.get('name'): link for link in root.iter('link')}
    pmodel = build_pinocchio_model(MODEL)
    total = sum(pmodel.inertias[i].mass for i in range(1, pmodel.njoints))
    assert total == pytest.approx(MODEL.masses.sum(), rel=1e-12)
    for j in range(MODEL.n_joints):
        inertial = links[link_name(j + 1)].find('inertial')
        assert float(inertial.find('mass').get('value')) == MODEL.masses[j]
        xyz = [float(v) for v in inertial.find('origin').get('xyz').split()]
        np.testing.assert_array_equal(xyz, MODEL.coms[j])
        tensor = inertial.find('inertia')
        got = np.array([[tensor.get(k) for k in ('ixx', 'ixy', 'ixz')],
                        [tensor.get(k) for k in ('ixy', 'iyy', 'iyz')],
                        [tensor.get(k) for k in ('ixz', 'iyz', 'izz')]], dtype=float)
        np.testing.assert_array_equal(got, MODEL.inertias[j])
        # pinocchio merges the fixed DH joint: the body's inertia, expressed in the joint frame,
        # must carry the same mass and (rotated) inertia about the CoM.
        body = pmodel.inertias[pmodel.getJointId(MODEL.joint_names[j])]
        assert body.mass == pytest.approx(MODEL.masses[j], rel=1e-12)
        np.testing.assert_allclose(np.linalg.eigvalsh(body.inertia),
                                   np.linalg.eigvalsh(MODEL.inertias[j]), rtol=1e-9)
    np.testing.assert_allclose(pmodel.armature, MODEL.armature)


def test_malformed_model_is_rejected():
    doc = yaml.safe_load(default_model_path().read_text())
    doc['joints'][0]['type'] = 'spherical'
    with pytest.raises(ValueError, match='unknown type'):
        model_from_dict(doc)
    doc = yaml.safe_load(default_model_path().read_text())
    doc['links'].pop()
    with pytest.raises(ValueError, match='6 joints but 5 links'):
        model_from_dict(doc)


@pytest.mark.parametrize('doc, says', [
    ('myhost\n', 'YAML mapping'),                      # /etc/hostname as model_file
    ({'name': 'x', 'links': []}, "KeyError 'joints'"),
    ({'name': 'x', 'joints': [{'name': 'a'}], 'links': [{}]}, 'malformed robot model'),
])
def test_a_file_that_is_no_robot_model_is_a_clear_value_error(doc, says):
    with pytest.raises(ValueError, match=says):
        model_from_dict(doc)
