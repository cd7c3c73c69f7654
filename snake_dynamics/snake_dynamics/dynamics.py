"""
Rigid-body dynamics of the robot on pinocchio: tau = M(q) qdd + C(q, qd) qd + G(q) (+ J^T w).

The pinocchio model comes from the description's generated URDF (the paper's Table 1 on
DH frame i, world gravity through the mount, rotor armature k_r^2 * I_m on every joint).
Joint vectors follow `RobotModel.joint_names`, SI units: m, rad, m/s, rad/s, m/s^2,
rad/s^2; generalised forces in N (insertion) and N*m (revolute joints).

Rotor model. Armature covers the rotor's own spin inertia k_r^2 * I_m * qdd_k. The paper's
Newton-Euler recursion (Eqs. 16, 18, 19) also couples each rotor with the motion of the link
that carries it: rotor k sits on link k-1 with its axis along joint k's axis z_{k-1} and spins
at k_r * qd_k relative to that link. That adds k_r * I_m * (omega_dot_{k-1} . z_{k-1}) to joint k
and a reaction moment k_r * I_m * (qdd_k z_{k-1} + qd_k omega_{k-1} x z_{k-1}) on link k-1
that every revolute joint below it carries. `Dynamics(rotor_coupling=True)` adds these
"rotor coupling" (gyroscopic) terms, computed from the DH kinematics; they are of order
I_m * |omega_dot| (~1e-8 N*m for this robot), so the default leaves them out and stays on
pinocchio's fast path. The rotor's inertia locked to its link is part of Table 1's link
inertia (the paper measured links with their motors), as in Siciliano et al. section 7.5.

Tip wrench. `tip_wrench` = (f_x, f_y, f_z, m_x, m_y, m_z) in base_link (N, N*m) is the
wrench the tip (origin of the last DH frame) exerts on the environment, the paper's
terminal force and moment; it adds J(q)^T w to the joint forces.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin
from snake_description.kinematics import frame_poses
from snake_description.model import default_model, RobotModel
from snake_description.types import SampledTrajectory
from snake_description.urdf import build_pinocchio_model

# m or rad: positions this far outside the limits (rounding) still count as inside
LIMIT_TOLERANCE = 1e-12


class DynamicsInputError(ValueError):
    """
    Bad input to a dynamics call.

    `reason` is machine-readable: 'length_mismatch', 'non_finite', 'outside_limits' or
    'unknown_joint'; str(error) says what to fix.
    """

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


class DynamicsTerms(NamedTuple):
    """
    The parts of tau = inertial + coriolis + gravity (+ tip) per point, each (..., n).

    Inertial = M(q) qdd, coriolis = C(q, qd) qd, gravity = G(q), tip = J(q)^T w.
    """

    inertial: np.ndarray
    coriolis: np.ndarray
    gravity: np.ndarray
    tip: np.ndarray

    @property
    def total(self) -> np.ndarray:
        return self.inertial + self.coriolis + self.gravity + self.tip


def dh_axes_and_origins(robot: RobotModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return axes z_0..z_{n-1} (..., n, 3) and origins 0..n (..., n + 1, 3) in base_link."""
    T = frame_poses(robot, q)
    return T[..., :-1, :3, 2], T[..., :3, 3]


def tip_jacobian(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    """
    Geometric Jacobian (..., 6, n) of the tip (origin of frame n) in base_link axes.

    Rows 0-2 linear velocity (m/s), rows 3-5 angular velocity (rad/s) per unit joint rate.
    """
    z, p = dh_axes_and_origins(robot, q)
    rev = ~robot.is_prismatic
    lever = p[..., -1:, :] - p[..., :-1, :]
    linear = np.where(rev[:, None], np.cross(z, lever), z)
    angular = np.where(rev[:, None], z, 0.0)
    return np.concatenate([linear, angular], axis=-1).swapaxes(-1, -2)


def rotor_coupling_torque(
        robot: RobotModel, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """
    Return the rotor coupling terms (module docstring) for states (..., n): shape (..., n).

    Beyond the armature k_r^2 I_m qdd; zero when the links carrying the rotors do not rotate.
    """
    z, _ = dh_axes_and_origins(robot, q)
    rev = ~robot.is_prismatic
    spin = rev * qd
    # Angular velocity and acceleration of links 0..n-1 (link 0 = base): the carriers of
    # rotors 1..n.
    omega = np.zeros(z.shape)
    omega[..., 1:, :] = np.cumsum(spin[..., :-1, None] * z[..., :-1, :], axis=-2)
    carrier_x_axis = np.cross(omega, z)  # omega_{k-1} x z_{k-1}
    omega_dot = np.zeros(z.shape)
    increments = (rev * qdd)[..., :, None] * z + spin[..., :, None] * carrier_x_axis
    omega_dot[..., 1:, :] = np.cumsum(increments[..., :-1, :], axis=-2)
    kI = robot.gear_ratio * robot.rotor_inertia
    own = kI * np.einsum('...kc,...kc->...k', omega_dot, z)
    moment = kI * (qdd[..., :, None] * z + qd[..., :, None] * carrier_x_axis)  # on link k-1
    carried = z @ moment.swapaxes(-1, -2)  # [i, k]: joint i's share of rotor k's moment
    reaction = rev * np.sum(np.triu(carried, k=1), axis=-1)
    return own + reaction


class Dynamics:
    """
    Inverse and forward dynamics of one robot.

    Not thread-safe (one pinocchio Data).

    robot: the RobotModel (default: the built-in one); gravity_world: (3,) m/s^2 in the world
    frame (default: the model's); rotor_coupling: add the rotor coupling terms.
    Every call checks its input and raises DynamicsInputError (a ValueError) on wrong
    shapes, NaN/inf, or positions outside the joint limits.
    """

    def __init__(self, robot: RobotModel | None = None, gravity_world=None,
                 rotor_coupling: bool = False):
        self.robot = robot if robot is not None else default_model()
        self.rotor_coupling = bool(rotor_coupling)
        self.model = build_pinocchio_model(self.robot)
        if gravity_world is not None:
            g = np.asarray(gravity_world, dtype=float)
            if g.shape != (3,) or not np.all(np.isfinite(g)):
                raise DynamicsInputError(
                    'non_finite', f'gravity must be 3 finite numbers, got {gravity_world!r}')
            self.model.gravity.linear = g
        order = [self.model.joints[self.model.getJointId(name)].idx_q
                 for name in self.robot.joint_names]
        if order != list(range(self.robot.n_joints)) or self.model.nq != self.robot.n_joints:
            raise RuntimeError(f'pinocchio joint order {order} differs from the model order')
        self.data = self.model.createData()
        self._pool = pin.ModelPool(self.model, 1)
        self._lower = self.robot.lower - LIMIT_TOLERANCE
        self._upper = self.robot.upper + LIMIT_TOLERANCE
        self.n = self.robot.n_joints

    # ----- input checks -------------------------------------------------------------------

    def _vector(self, name: str, x, batch: bool, count: int | None = None) -> np.ndarray:
        a = np.asarray(x, dtype=float)
        shape_ok = (a.ndim == 2 and a.shape[1] == self.n and (
            count is None or a.shape[0] == count)) if batch \
            else a.shape == (self.n,)
        if not shape_ok:
            want = f'(N, {self.n})' if count is None else f'({count}, {self.n})'
            raise DynamicsInputError('length_mismatch',
                                     f'{name} has shape {a.shape}; expected '
                                     f'{want if batch else (self.n,)}')
        if not np.isfinite(a).all():
            raise DynamicsInputError('non_finite', f'{name} contains NaN or infinite values')
        return a

    def _positions(self, q, batch: bool = False) -> np.ndarray:
        q = self._vector('q', q, batch)
        outside = (q < self._lower) | (q > self._upper)
        if outside.any():
            j = int(np.argwhere(outside)[0][-1])
            raise DynamicsInputError('outside_limits',
                                     f'{self.robot.joint_names[j]} position {q[outside][0]!r} is '
                                     f'outside its limits [{self.robot.lower[j]}, '
                                     f'{self.robot.upper[j]}]')
        return q

    def _wrench(self, w, count: int | None) -> np.ndarray | None:
        if w is None:
            return None
        a = np.asarray(w, dtype=float)
        if count is not None and a.shape == (6,):
            a = np.broadcast_to(a, (count, 6))
        want = (6,) if count is None else (count, 6)
        if a.shape != want:
            raise DynamicsInputError('length_mismatch',
                                     f'tip_wrench has shape {a.shape}; expected {want}')
        if not np.isfinite(a).all():
            raise DynamicsInputError('non_finite', 'tip_wrench contains NaN or infinite values')
        return a

    def _extras(self, q, qd, qdd, w) -> np.ndarray | float:
        """Rotor coupling and tip terms (0.0 when neither applies)."""
        extra = 0.0
        if self.rotor_coupling:
            extra = rotor_coupling_torque(self.robot, q, qd, qdd)
        if w is not None:
            extra = extra + np.einsum('...rn,...r->...n', tip_jacobian(self.robot, q), w)
        return extra

    # ----- single states --------------------------------------------------------------------

    def rnea(self, q, qd, qdd, tip_wrench=None) -> np.ndarray:
        """Joint forces (n,) realising accelerations qdd at state (q, qd)."""
        q = self._positions(q)
        qd, qdd = self._vector('qd', qd, False), self._vector('qdd', qdd, False)
        w = self._wrench(tip_wrench, None)
        tau = pin.rnea(self.model, self.data, q, qd, qdd).copy()
        return tau + self._extras(q, qd, qdd, w)

    def mass_matrix(self, q) -> np.ndarray:
        """M(q) (n, n), symmetric positive definite, with armature (and rotor coupling)."""
        q = self._positions(q)
        M = pin.crba(self.model, self.data, q)
        M = np.triu(M) + np.triu(M, 1).T
        if self.rotor_coupling:
            zeros = np.zeros((self.n, self.n))
            M = M + rotor_coupling_torque(self.robot, np.broadcast_to(q, (self.n, self.n)), zeros,
                                          np.eye(self.n)).T
        return M

    def gravity(self, q) -> np.ndarray:
        """G(q) (n,): the joint forces that hold the robot still against gravity."""
        q = self._positions(q)
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()

    def coriolis(self, q, qd) -> np.ndarray:
        """C(q, qd) qd (n,): centrifugal and Coriolis forces (the paper's C(theta, theta_dot))."""
        q = self._positions(q)
        qd = self._vector('qd', qd, False)
        h = pin.nonLinearEffects(
            self.model, self.data, q, qd) - pin.computeGeneralizedGravity(self.model, self.data, q)
        if self.rotor_coupling:
            h = h + rotor_coupling_torque(self.robot, q, qd, np.zeros(self.n))
        return h

    def aba(self, q, qd, tau, tip_wrench=None) -> np.ndarray:
        """Forward dynamics: accelerations (n,) under joint forces tau at state (q, qd)."""
        q = self._positions(q)
        qd, tau = self._vector('qd', qd, False), self._vector('tau', tau, False)
        w = self._wrench(tip_wrench, None)
        if w is not None:
            tau = tau - tip_jacobian(self.robot, q).T @ w
        if not self.rotor_coupling:
            return pin.aba(self.model, self.data, q, qd, tau).copy()
        bias = pin.nonLinearEffects(self.model, self.data, q, qd) + rotor_coupling_torque(
            self.robot, q, qd, np.zeros(self.n))
        return np.linalg.solve(self.mass_matrix(q), tau - bias)

    def energy(self, q, qd) -> tuple[float, float]:
        """
        (kinetic, potential) energy in J.

        Kinetic includes the rotors (1/2 qd^T M qd), potential is gravity's, zero at the world
        origin.
        """
        M = self.mass_matrix(q)
        qd = self._vector('qd', qd, False)
        kinetic = 0.5 * float(qd @ M @ qd)
        return kinetic, float(pin.computePotentialEnergy(self.model, self.data,
                                                         np.asarray(q, dtype=float)))

    # ----- batches ----------------------------------------------------------------------------

    def _batch(self, q, qd, qdd, tip_wrench):
        q = self._positions(q, batch=True)
        N = q.shape[0]
        qd, qdd = self._vector('qd', qd, True, N), self._vector('qdd', qdd, True, N)
        return q, qd, qdd, self._wrench(tip_wrench, N)

    def _rnea_columns(self, q, qd, qdd) -> np.ndarray:
        tau = pin.rneaInParallel(1, self._pool, np.asfortranarray(q.T), np.asfortranarray(qd.T),
                                 np.asfortranarray(qdd.T))
        return np.asarray(tau).T

    def rnea_batch(self, q, qd, qdd, tip_wrench=None) -> np.ndarray:
        """Joint forces (N, n) for N states given as (N, n) arrays; tip_wrench (6,) or (N, 6)."""
        q, qd, qdd, w = self._batch(q, qd, qdd, tip_wrench)
        return self._rnea_columns(q, qd, qdd) + self._extras(q, qd, qdd, w)

    def terms_batch(self, q, qd, qdd, tip_wrench=None) -> DynamicsTerms:
        """
        Return the paper's Eq. (8) split per point.

        M qdd, C qd, G and the tip's J^T w, each (N, n).
        """
        q, qd, qdd, w = self._batch(q, qd, qdd, tip_wrench)
        zero = np.zeros_like(q)
        gravity = self._rnea_columns(q, zero, zero)
        moving = self._rnea_columns(q, qd, zero)
        full = self._rnea_columns(q, qd, qdd)
        coriolis, inertial = moving - gravity, full - moving
        if self.rotor_coupling:
            coriolis = coriolis + rotor_coupling_torque(self.robot, q, qd, zero)
            inertial = inertial + rotor_coupling_torque(self.robot, q, zero, qdd)
        tip = zero if w is None else np.einsum('...rn,...r->...n', tip_jacobian(self.robot, q), w)
        return DynamicsTerms(inertial, coriolis, gravity, tip)

    def trajectory_torques(self, traj: SampledTrajectory, tip_wrench=None) -> np.ndarray:
        """Return the joint forces (N, n) along a sampled trajectory, in its joint order."""
        try:
            cols = np.array([self.robot.index(name) for name in traj.joint_names])
        except KeyError as e:
            raise DynamicsInputError('unknown_joint', str(e.args[0])) from None
        if sorted(cols.tolist()) != list(range(self.n)):
            raise DynamicsInputError('length_mismatch',
                                     f'trajectory joints {list(traj.joint_names)} are not the '
                                     f"robot's {list(self.robot.joint_names)}")
        inverse = np.argsort(cols)  # model column j comes from trajectory column inverse[j]
        tau = self.rnea_batch(traj.q[:, inverse], traj.qd[:, inverse], traj.qdd[:, inverse],
                              tip_wrench)
        return tau[:, cols]
