"""
Reference recursive Newton-Euler in numpy, from the DH table: the paper's Eqs.

(12)-(19).

Written independently of pinocchio and the URDF (it reads only the DH rows, Table 1 and the
rotor data of the RobotModel) to cross-check `dynamics.Dynamics`, and laid out so that a
reader of the paper recognises it. Frame i is DH frame i (distal end of link i); every vector
of link i is expressed in frame i, as in the paper and in Siciliano et al., *Robotics:
Modelling, Planning and Control*, section 7.5 (the formulation the paper adapts from Luh et al.).

Notation: R_i = ^{i-1}R_i (Eq. 10); r_i = ^i r_{i-1,i} = (a_i, d_i sin(alpha_i), d_i cos(alpha_i))
(Eq. 9, the origin of frame i seen from frame i-1, expressed in frame i); c_i = ^i r_{i,C_i}
(Table 1's centre of mass); z0 = (0, 0, 1). Rotor i sits on link i-1 with its axis along
z_{i-1} (z0 in frame i-1), gear ratio k_r, spin inertia I_m. Gravity enters as the base
acceleration rho_dd_0 = -g (g in base_link).

Corrections to the printed equations (each is the physics the paper intends):
- Eq. (11): ^{i-1}P_i = (a cos(theta), a sin(theta), d), not (a cos(alpha), a sin(alpha), d);
  only with theta does ^{i-1}R_i^T ^{i-1}P_i give Eq. (9)'s (a, d sin(alpha), d cos(alpha)).
- Eq. (8): M is n x n (printed 6 x 4) and C(theta, theta_dot) stands for the vector C theta_dot.
- Eq. (13): the index typos (R_i, theta_i) read R_j, theta_j, as in the second printing.
- Eq. (14): the prismatic term is d_dd * z0 (printed without z0), and the Coriolis term is
  2 d_dot omega_j x R^T z0 with the link's own angular velocity ^j omega_j, not ^i omega_i.
- Eqs. (14), (15): the centripetal terms use ^j omega_j (printed ^i omega_i, a vector of
  another frame and another link).
- Eq. (16): the rotor's gyroscopic term is k_r theta_dot_j (omega_{j-1} x z_m), the cross
  product with the carrier's angular velocity (printed with its acceleration, which has
  the wrong units).
- Eq. (18): omega x (I omega) has no factor 2, and the moment of the force passed on to
  the next link about the centre of mass, (R_k F_k) x r_{j,C_j}, is missing in print.
- Eq. (19): the rotor term k_r I_m omega_dot_m^T z_m is the rotor's own inertial torque
  reflected through the gear (k_r^2 I_m theta_dd plus the carrier's share).
"""
from __future__ import annotations

import numpy as np
from snake_description.model import RobotModel

Z0 = np.array([0.0, 0.0, 1.0])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return a x b for 3-vectors (np.cross is slow on single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _rotation(theta: float, alpha: float) -> np.ndarray:
    """^{i-1}R_i of standard DH, Eq. (10)."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array([[ct, -st * ca, st * sa],
                     [st, ct * ca, -ct * sa],
                     [0.0, sa, ca]])


def newton_euler(robot: RobotModel, q, qd, qdd, gravity_base=None, tip_wrench=None,
                 rotor_coupling: bool = True) -> np.ndarray:
    """
    Joint forces (n,) (N for prismatic, N*m for revolute joints) by the recursion.

    q, qd, qdd: (n,) in the model's joint order (SI). gravity_base: (3,) m/s^2 in base_link
    (default: the model's). tip_wrench: (f, m) in base_link that the tip exerts on the
    environment (the paper's terminal force and moment), default zero. rotor_coupling:
    keep the rotor's carrier acceleration and gyroscopic terms of Eqs. (16), (18), (19);
    False keeps only the reflected inertia k_r^2 I_m qdd (pinocchio's armature).
    """
    n = robot.n_joints
    q, qd, qdd = (np.asarray(v, dtype=float).reshape(n) for v in (q, qd, qdd))
    g = robot.gravity_base if gravity_base is None else np.asarray(gravity_base, dtype=float)
    prismatic = robot.is_prismatic
    kr, Im = robot.gear_ratio, robot.rotor_inertia
    R = []
    for j in range(n):
        theta = robot.dh_theta[j] + (0.0 if prismatic[j] else q[j])
        R.append(_rotation(theta, robot.dh_alpha[j]))
    d = robot.dh_d + np.where(prismatic, q, 0.0)
    r = [np.array([robot.dh_a[j], d[j] * np.sin(robot.dh_alpha[j]),
                   d[j] * np.cos(robot.dh_alpha[j])])
         for j in range(n)]                                                     # Eq. (9)

    # (a) Forward recursion, Eqs. (12)-(16), base -> tip.
    w_prev, wd_prev, pdd_prev = np.zeros(3), np.zeros(3), -g
    w, wd, pdd, pdd_c, wd_m = [], [], [], [], []
    for j in range(n):
        Rt = R[j].T
        if prismatic[j]:
            w_j = Rt @ w_prev                                                      # Eq. (12), J1
            wd_j = Rt @ wd_prev                                                    # Eq. (13), J1
            pdd_j = (Rt @ (pdd_prev + qdd[j] * Z0) + 2.0 * qd[j] * _cross(w_j, Rt @ Z0)
                     + _cross(wd_j, r[j]) + _cross(w_j, _cross(w_j, r[j])))  # Eq. (14), J1
        else:
            w_j = Rt @ (w_prev + qd[j] * Z0)                                       # Eq. (12)
            wd_j = Rt @ (wd_prev + qdd[j] * Z0 + qd[j] * _cross(w_prev, Z0))     # Eq. (13)
            pdd_j = Rt @ pdd_prev + _cross(wd_j, r[j]) + _cross(w_j, _cross(w_j, r[j]))  # Eq. (14)
        c = robot.coms[j]
        pdd_c.append(pdd_j + _cross(wd_j, c) + _cross(w_j, _cross(w_j, c)))  # Eq. (15)
        # Eq. (16), frame j-1
        if rotor_coupling:
            wd_m.append(wd_prev + kr * qdd[j] * Z0 + kr * qd[j] * _cross(w_prev, Z0))
        else:
            wd_m.append(kr * qdd[j] * Z0)
        w.append(w_j), wd.append(wd_j), pdd.append(pdd_j)
        w_prev, wd_prev, pdd_prev = w_j, wd_j, pdd_j

    # (b) Backward recursion, Eqs. (17)-(19), tip -> base.
    R0n = np.eye(3)  # orientation of frame n in base_link, for the terminal wrench
    for Rj in R:
        R0n = R0n @ Rj
    wrench = np.zeros(6) if tip_wrench is None else np.asarray(tip_wrench, dtype=float)
    F_next, M_next = R0n.T @ wrench[:3], R0n.T @ wrench[3:]  # in frame n = frame n+1
    R_next = np.eye(3)
    tau = np.zeros(n)
    for j in reversed(range(n)):
        m, I, c = robot.masses[j], robot.inertias[j], robot.coms[j]
        F_passed, M_passed = R_next @ F_next, R_next @ M_next
        F_j = m * pdd_c[j] + F_passed                                              # Eq. (17)
        M_j = (-_cross(F_j, r[j] + c) + M_passed + _cross(F_passed, c)
               + I @ wd[j] + _cross(w[j], I @ w[j]))                             # Eq. (18)
        if rotor_coupling and j + 1 < n:  # rotor j+1 rides on link j, axis z_j = z0 in frame j
            k = j + 1
            M_j = M_j + kr * qdd[k] * Im * Z0 + kr * qd[k] * Im * _cross(w[j], Z0)
        # z_{j-1} in frame j
        axis = R[j].T @ Z0
        rotor = kr * Im * float(wd_m[j] @ Z0)
        tau[j] = (F_j @ axis if prismatic[j] else M_j @ axis) + rotor             # Eq. (19)
        F_next, M_next, R_next = F_j, M_j, R[j]
    return tau


def newton_euler_batch(robot: RobotModel, q, qd, qdd, **kwargs) -> np.ndarray:
    """newton_euler over (N, n) arrays, one state at a time: (N, n)."""
    q, qd, qdd = (np.asarray(v, dtype=float) for v in (q, qd, qdd))
    return np.array([
        newton_euler(robot, q[k], qd[k], qdd[k], **kwargs) for k in range(q.shape[0])])
