"""
Forward kinematics by standard DH (the paper's Eq. 1), vectorised over configurations.

All poses are in `base_link`, metres. Frame i sits at the distal end of link i; frame 0 is
base_link itself. A configuration is ordered as `RobotModel.joint_names`.
"""
from __future__ import annotations

import numpy as np

from .model import RobotModel


def dh_transforms(model: RobotModel, q: np.ndarray) -> np.ndarray:
    """Per-joint DH transforms ^{i-1}T_i for q of shape (..., n): shape (..., n, 4, 4)."""
    q = np.asarray(q, dtype=float)
    if q.shape[-1] != model.n_joints:
        raise ValueError(f'configuration has {q.shape[-1]} values; the robot has '
                         f'{model.n_joints} joints')
    prism = model.is_prismatic
    theta = model.dh_theta + np.where(prism, 0.0, q)
    d = model.dh_d + np.where(prism, q, 0.0)
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(model.dh_alpha), np.sin(model.dh_alpha)
    a = model.dh_a
    T = np.zeros(q.shape + (4, 4))
    T[..., 0, 0] = ct
    T[..., 0, 1] = -st * ca
    T[..., 0, 2] = st * sa
    T[..., 0, 3] = a * ct
    T[..., 1, 0] = st
    T[..., 1, 1] = ct * ca
    T[..., 1, 2] = -ct * sa
    T[..., 1, 3] = a * st
    T[..., 2, 1] = np.broadcast_to(sa, q.shape)
    T[..., 2, 2] = np.broadcast_to(ca, q.shape)
    T[..., 2, 3] = d
    T[..., 3, 3] = 1.0
    return T


def frame_poses(model: RobotModel, q: np.ndarray) -> np.ndarray:
    """Poses of frames 0..n in base_link for q (..., n): shape (..., n + 1, 4, 4)."""
    A = dh_transforms(model, q)
    out = np.empty(A.shape[:-3] + (model.n_joints + 1, 4, 4))
    out[..., 0, :, :] = np.eye(4)
    for i in range(model.n_joints):
        out[..., i + 1, :, :] = out[..., i, :, :] @ A[..., i, :, :]
    return out


def joint_positions(model: RobotModel, q: np.ndarray) -> np.ndarray:
    """Origins of frames 0..n in base_link (m): shape (..., n + 1, 3)."""
    return frame_poses(model, q)[..., :3, 3]


def tip_position(model: RobotModel, q: np.ndarray) -> np.ndarray:
    """Tool tip (origin of the last frame) in base_link (m): shape (..., 3)."""
    return frame_poses(model, q)[..., -1, :3, 3]
