"""
Closed-form tip kinematics of the P5R chain for teleoperation (no rclpy).

Closed-form forward kinematics of the P5R chain for teleoperation (no rclpy): the tip position and
its Jacobian, from the model's DH parameters (prismatic insertion along z, the plane rotation, four
parallel bends). Positions in m in base_link, joints in model order (m, rad).
"""
from __future__ import annotations

import math

import numpy as np
from snake_description.model import RobotModel


def tip_positions(model: RobotModel, Q: np.ndarray) -> np.ndarray:
    """
    Return the tips of configurations Q.

    Tip (K, 3) m in base_link of configurations Q (K, 6), closed form of the P5R chain
    (prismatic insertion along z, plane rotation, four parallel bends; DH of the model).
    """
    Q = np.atleast_2d(Q)
    a, d, th = model.dh_a, model.dh_d, model.dh_theta
    phi = Q[:, 1] + th[1]
    psi = np.cumsum(Q[:, 2:6] + th[2:6], axis=1)
    r = a[1] + (a[2:6] * np.cos(psi)).sum(axis=1)
    z = d[0] + Q[:, 0] + (a[2:6] * np.sin(psi)).sum(axis=1)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def tip_jacobian(model: RobotModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the tip and its Jacobian at one configuration.

    Tip (3,) m and its Jacobian (3, 6) (m per m or rad) at one configuration, closed form
    (plain floats: at one configuration numpy's per-call cost would dominate).
    """
    a, d, th = chain_of(model)
    qs = q.tolist()
    phi = qs[1] + th[1]
    c, s = math.cos(phi), math.sin(phi)
    psi, ac, as_ = 0.0, [], []
    for k in range(4):
        psi += qs[2 + k] + th[2 + k]
        ac.append(a[2 + k] * math.cos(psi))
        as_.append(a[2 + k] * math.sin(psi))
    r = a[1] + ac[0] + ac[1] + ac[2] + ac[3]
    dr = [-(as_[0] + as_[1] + as_[2] + as_[3]), -(as_[1] + as_[2] + as_[3]), -(as_[2] + as_[3]),
          -as_[3]]
    dz = [ac[0] + ac[1] + ac[2] + ac[3], ac[1] + ac[2] + ac[3], ac[2] + ac[3], ac[3]]
    J = np.array([[0.0, -r * s, dr[0] * c, dr[1] * c, dr[2] * c, dr[3] * c],
                  [0.0, r * c, dr[0] * s, dr[1] * s, dr[2] * s, dr[3] * s],
                  [1.0, 0.0, dz[0], dz[1], dz[2], dz[3]]])
    return np.array([r * c, r * s, d[0] + qs[0] + as_[0] + as_[1] + as_[2] + as_[3]]), J


_CHAINS: dict = {}


def chain_of(model: RobotModel):
    """Return the DH lists (a, d, theta) of a model as plain floats (cached)."""
    hit = _CHAINS.get(id(model))
    if hit is None or hit[0] is not model:
        hit = (model, (model.dh_a.tolist(), model.dh_d.tolist(), model.dh_theta.tolist()))
        _CHAINS[id(model)] = hit
    return hit[1]
