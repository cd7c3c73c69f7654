"""Forward kinematics: hand-computed values and pinocchio (built from the generated URDF)."""
import numpy as np
import pinocchio as pin
import pytest
from snake_description import default_model, frame_poses, joint_positions, tip_position
from snake_description.urdf import build_pinocchio_model, link_name

MODEL = default_model()


def random_configs(n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(MODEL.lower, MODEL.upper, size=(n, MODEL.n_joints))


def test_zero_configuration_is_an_L():
    # docs/robot.md: 100 mm along base z, then 320 mm along base x.
    np.testing.assert_allclose(tip_position(MODEL, np.zeros(6)), [0.320, 0.0, 0.100], atol=1e-15)
    np.testing.assert_allclose(joint_positions(MODEL, np.zeros(6))[1], [0.0, 0.0, 0.100], atol=1e-15)


def test_hand_computed_bent_pose():
    # Full insertion, plane at 90 deg, first bend 90 deg: link 2 goes along +y, the remaining
    # four links go straight up along base z (the bend axis z2 = (sin phi, -cos phi, 0) = +x).
    q = np.array([0.002, np.pi / 2, np.pi / 2, 0, 0, 0])
    p = joint_positions(MODEL, q)
    np.testing.assert_allclose(p[2], [0.0, 0.064, 0.102], atol=1e-15)
    np.testing.assert_allclose(p[-1], [0.0, 0.064, 0.102 + 4 * 0.064], atol=1e-15)


def test_batch_equals_single():
    Q = random_configs(50)
    batch = frame_poses(MODEL, Q)
    for q, T in zip(Q, batch):
        np.testing.assert_array_equal(frame_poses(MODEL, q), T)


def test_numpy_fk_equals_pinocchio_on_1000_configurations():
    pmodel = build_pinocchio_model(MODEL)
    data = pmodel.createData()
    base_id = pmodel.getFrameId('base_link')
    frame_ids = [pmodel.getFrameId(link_name(i)) for i in range(1, MODEL.n_joints + 1)]
    q_index = [pmodel.joints[pmodel.getJointId(n)].idx_q for n in MODEL.joint_names]
    worst = 0.0
    for q in random_configs(1000, seed=1):
        qp = np.zeros(pmodel.nq)
        qp[q_index] = q
        pin.framesForwardKinematics(pmodel, data, qp)
        wMb = data.oMf[base_id]
        ours = frame_poses(MODEL, q)
        for i, fid in enumerate(frame_ids, start=1):
            bMi = (wMb.inverse() * data.oMf[fid]).homogeneous
            worst = max(worst, np.abs(bMi[:3, 3] - ours[i, :3, 3]).max())
            np.testing.assert_allclose(bMi[:3, :3], ours[i, :3, :3], atol=1e-12)
    assert worst <= 1e-12


def test_wrong_length_configuration_raises():
    with pytest.raises(ValueError, match='6 joints'):
        tip_position(MODEL, np.zeros(5))
