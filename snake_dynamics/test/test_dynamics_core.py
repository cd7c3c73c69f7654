"""Dynamics core: pinocchio against the reference Newton-Euler, hand-checked cases, physics."""
import dataclasses

import numpy as np
import pytest
from snake_description import default_model
from snake_description.types import SampledTrajectory
from snake_dynamics.dynamics import Dynamics, DynamicsInputError, rotor_coupling_torque
from snake_dynamics.reference import newton_euler, newton_euler_batch

ROBOT = default_model()
N = ROBOT.n_joints
G = 9.81  # |gravity| of the mount, for the by-hand moment sums


def _states(rng, count, robot=ROBOT):
    """Random states within the position limits and up to the velocity/acceleration limits."""
    q = rng.uniform(robot.lower, robot.upper, (count, N))
    qd = rng.uniform(-1, 1, (count, N)) * robot.velocity_limit
    qdd = rng.uniform(-1, 1, (count, N)) * robot.acceleration_limit
    return q, qd, qdd


@pytest.fixture(scope='module')
def dyn():
    return Dynamics()


@pytest.fixture(scope='module')
def dyn_rotor():
    return Dynamics(rotor_coupling=True)


def test_gravity_in_base_link_is_along_minus_y():
    np.testing.assert_allclose(ROBOT.gravity_base, [0, -G, 0], atol=1e-12)


def test_pinocchio_matches_the_reference_on_1000_random_states(dyn, dyn_rotor, record_property):
    rng = np.random.default_rng(11)
    q, qd, qdd = _states(rng, 1000)
    wrench = rng.normal(size=(1000, 6)) * [0.1, 0.1, 0.1, 0.01, 0.01, 0.01]
    armature_only = newton_euler_batch(ROBOT, q, qd, qdd, rotor_coupling=False)
    full = np.array([newton_euler(ROBOT, q[k], qd[k], qdd[k], tip_wrench=wrench[k])
                     for k in range(1000)])
    assert np.abs(dyn.rnea_batch(q, qd, qdd) - armature_only).max() <= 1e-9
    assert np.abs(dyn_rotor.rnea_batch(q, qd, qdd, wrench) - full).max() <= 1e-9
    full_free = newton_euler_batch(ROBOT, q, qd, qdd)
    gyro = np.abs(full_free - armature_only).max()
    record_property('rotor_coupling_max_Nm', gyro)
    # The rotor coupling terms are real but tiny: nonzero, below I_m * (2 * 10 + 2 * 2 * 2) * n.
    assert 1e-10 < gyro < ROBOT.rotor_inertia * ROBOT.gear_ratio * 28 * N


def test_static_gravity_matches_the_reference_to_1e_12(dyn):
    rng = np.random.default_rng(12)
    q, _, _ = _states(rng, 1000)
    zero = np.zeros(N)
    ref = np.array([newton_euler(ROBOT, qk, zero, zero) for qk in q])
    assert np.abs(np.array([dyn.gravity(qk) for qk in q]) - ref).max() <= 1e-12


def test_large_rotor_still_agrees_with_the_reference():
    """A robot with a big geared rotor makes the coupling terms dominant; both models agree."""
    big = dataclasses.replace(ROBOT, rotor_inertia=2e-6, gear_ratio=5.0)
    dyn_big = Dynamics(big, rotor_coupling=True)
    rng = np.random.default_rng(13)
    q, qd, qdd = _states(rng, 200, big)
    ref = newton_euler_batch(big, q, qd, qdd)
    coupling = np.abs(ref - newton_euler_batch(big, q, qd, qdd, rotor_coupling=False)).max()
    assert coupling > 1e-4
    assert np.abs(dyn_big.rnea_batch(q, qd, qdd) - ref).max() <= 1e-9 * max(1.0, np.abs(ref).max())


def _com_base_at_zero_bends(phi):
    """
    Return the links' centres of mass for q = (0, phi, 0, 0, 0, 0), by hand.

    CoM of links 1..n in base_link for q = (0, phi, 0, 0, 0, 0), by hand: link 1 has the base axes.

    Links >= 2 have axes Rz(phi) Rx(pi/2), i.e. (x, y, z) -> (x, -z, y) then a yaw.
    """
    out = []
    x_origin = 0.0
    for i in range(N):
        cx, cy, cz = ROBOT.coms[i]
        if i == 0:
            out.append([cx, cy, ROBOT.dh_d[0] + cz])
            continue
        x_origin += ROBOT.dh_a[i]
        local = np.array([x_origin + cx, -cz, cy])
        c, s = np.cos(phi), np.sin(phi)
        out.append([c * local[0] - s * local[1], s * local[0] + c * local[1],
                    ROBOT.dh_d[0] + local[2]])
    return np.array(out)


def test_gravity_at_zero_by_hand(dyn):
    com = _com_base_at_zero_bends(0.0)
    # The plane joint's axis is base z: holding torque = g * sum m_i x_i over links 2..n.
    expected_plane = G * np.sum(ROBOT.masses[1:] * com[1:, 0])
    tau = dyn.gravity(np.zeros(N))
    assert abs(tau[1] - expected_plane) <= 1e-12
    assert expected_plane > 0.05  # the arm sticks out sideways: a real moment
    # Insertion (along base z) and the bend axes (along base -y, parallel to gravity) feel none.
    np.testing.assert_allclose(tau[[0, 2, 3, 4, 5]], 0.0, atol=1e-12)


def test_gravity_at_plane_quarter_turn_by_hand(dyn):
    q = np.zeros(N)
    q[1] = np.pi / 2
    com = _com_base_at_zero_bends(np.pi / 2)
    tau = dyn.gravity(q)
    # Plane joint: axis base z through the origin; moment arm is the CoM's base x.
    assert abs(tau[1] - G * np.sum(ROBOT.masses[1:] * com[1:, 0])) <= 1e-12
    # Bend joint j (axis z_{j-1} = base +x through (0, y_o, d_0)): holding torque is
    # -g * sum over links i >= j of m_i * (z_i - d_0).
    for j in range(2, N):
        expected = -G * np.sum(ROBOT.masses[j:] * (com[j:, 2] - ROBOT.dh_d[0]))
        assert abs(tau[j] - expected) <= 1e-12, j
    assert abs(tau[0]) <= 1e-12


def test_single_bend_joint_moving_with_the_rest_locked(dyn):
    """
    bend_4 alone at q = 0.

    Its axis is vertical (no gravity torque), so tau = (Izz + m ((a + cx)^2 + cy^2) + k_r^2 I_m) *
    qdd, independent of qd.
    """
    j = N - 1
    m, (cx, cy, _), inertia = ROBOT.masses[j], ROBOT.coms[j], ROBOT.inertias[j]
    inertia_about_axis = (inertia[2, 2] + m * ((ROBOT.dh_a[j] + cx) ** 2 + cy ** 2)
                          + ROBOT.gear_ratio ** 2 * ROBOT.rotor_inertia)
    for rate, accel in [(0.0, 3.0), (1.5, 0.0), (-2.0, -7.0)]:
        qd, qdd = np.zeros(N), np.zeros(N)
        qd[j], qdd[j] = rate, accel
        tau = dyn.rnea(np.zeros(N), qd, qdd)
        assert abs(tau[j] - inertia_about_axis * accel) <= 1e-15


def test_insertion_alone_pushes_the_whole_mass(dyn):
    qdd = np.zeros(N)
    qdd[0] = 0.1
    tau = dyn.rnea(np.array([0.001, 0, 0, 0, 0, 0]), np.zeros(N), qdd)
    expected = (ROBOT.masses.sum() + ROBOT.gear_ratio ** 2 * ROBOT.rotor_inertia) * 0.1
    assert abs(tau[0] - expected) <= 1e-15


@pytest.mark.parametrize('coupling', [False, True])
def test_mass_matrix_and_equation_of_motion(coupling):
    dyn = Dynamics(rotor_coupling=coupling)
    rng = np.random.default_rng(14)
    q, qd, qdd = _states(rng, 50)
    for k in range(50):
        M = dyn.mass_matrix(q[k])
        assert np.array_equal(M, M.T) or np.abs(M - M.T).max() <= 1e-18
        assert np.linalg.eigvalsh(M).min() > 0
        tau = dyn.rnea(q[k], qd[k], qdd[k])
        np.testing.assert_allclose(tau, M @ qdd[k] + dyn.coriolis(q[k], qd[k]) + dyn.gravity(q[k]),
                                   rtol=0, atol=1e-14)
        np.testing.assert_allclose(dyn.rnea(q[k], np.zeros(N), np.zeros(N)), dyn.gravity(q[k]),
                                   rtol=0, atol=1e-15)
        np.testing.assert_allclose(dyn.aba(q[k], qd[k], tau), qdd[k], rtol=0, atol=1e-9)


def test_aba_inverts_rnea_with_a_tip_wrench(dyn):
    rng = np.random.default_rng(15)
    q, qd, qdd = _states(rng, 20)
    for k in range(20):
        w = rng.normal(size=6) * 0.01
        tau = dyn.rnea(q[k], qd[k], qdd[k], tip_wrench=w)
        np.testing.assert_allclose(dyn.aba(q[k], qd[k], tau, tip_wrench=w), qdd[k], rtol=0,
                                   atol=1e-8)


def test_tip_force_is_virtual_work(dyn):
    """A static tip force f needs joint forces tau with tau . dq = f . dp for any small dq."""
    from snake_description import tip_position
    rng = np.random.default_rng(16)
    q = np.array([0.001, 0.3, 0.4, -0.2, 0.5, 0.1])
    f = np.array([0.2, -0.1, 0.3])
    tau = dyn.rnea(q, np.zeros(N), np.zeros(N), tip_wrench=np.r_[f, 0, 0, 0]) - dyn.gravity(q)
    for _ in range(5):
        dq = rng.normal(size=N) * 1e-7
        dq[0] = abs(dq[0])
        dp = tip_position(ROBOT, q + dq) - tip_position(ROBOT, q)
        assert abs(tau @ dq - f @ dp) <= 1e-12


def test_batch_equals_single_calls_and_terms_add_up(dyn_rotor):
    rng = np.random.default_rng(17)
    q, qd, qdd = _states(rng, 30)
    w = np.array([0.1, 0, 0, 0, 0.01, 0])
    batch = dyn_rotor.rnea_batch(q, qd, qdd, tip_wrench=w)
    single = np.array([dyn_rotor.rnea(q[k], qd[k], qdd[k], tip_wrench=w) for k in range(30)])
    np.testing.assert_allclose(batch, single, rtol=0, atol=1e-15)
    terms = dyn_rotor.terms_batch(q, qd, qdd, tip_wrench=w)
    np.testing.assert_allclose(terms.total, batch, rtol=0, atol=1e-15)
    for k in range(0, 30, 7):
        np.testing.assert_allclose(terms.inertial[k], dyn_rotor.mass_matrix(q[k]) @ qdd[k], rtol=0,
                                   atol=1e-15)
        np.testing.assert_allclose(terms.coriolis[k], dyn_rotor.coriolis(q[k], qd[k]), rtol=0,
                                   atol=1e-15)
        np.testing.assert_allclose(terms.gravity[k], dyn_rotor.gravity(q[k]), rtol=0, atol=1e-15)


def test_trajectory_torques_follow_the_trajectory_column_order(dyn):
    rng = np.random.default_rng(18)
    q, qd, qdd = _states(rng, 5)
    order = [5, 2, 0, 1, 4, 3]
    traj = SampledTrajectory([ROBOT.joint_names[k] for k in order], np.arange(5.0),
                             q[:, order], qd[:, order], qdd[:, order])
    np.testing.assert_allclose(dyn.trajectory_torques(traj), dyn.rnea_batch(q, qd, qdd)[:, order],
                               atol=1e-15)
    bad = SampledTrajectory(['x', *ROBOT.joint_names[1:]], np.arange(5.0), q, qd, qdd)
    with pytest.raises(DynamicsInputError) as err:
        dyn.trajectory_torques(bad)
    assert err.value.reason == 'unknown_joint'


def _rk4_free(dyn, q, qd, dt, steps):
    """Integrate tau = 0 (free motion under gravity) with classical RK4."""
    def f(x):
        return np.r_[x[N:], dyn.aba(x[:N], x[N:], np.zeros(N))]
    x = np.r_[q, qd]
    for _ in range(steps):
        k1 = f(x)
        k2 = f(x + dt / 2 * k1)
        k3 = f(x + dt / 2 * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x[:N], x[N:]


@pytest.mark.parametrize('robot, coupling', [
    (ROBOT, False),
    (dataclasses.replace(ROBOT, rotor_inertia=2e-6, gear_ratio=5.0), True),
])
def test_free_motion_conserves_energy(robot, coupling):
    """
    Work-energy balance with no joint forces: T + V stays constant to integration error.

    The big-rotor case checks that the rotor coupling terms are conservative too.
    """
    dyn = Dynamics(robot, rotor_coupling=coupling)
    q0 = np.array([0.001, 0.2, 0.3, -0.4, 0.2, 0.1])
    qd0 = np.array([0.0, 0.5, -1.0, 1.0, 0.5, -0.5])
    e0 = sum(dyn.energy(q0, qd0))
    q1, qd1 = _rk4_free(dyn, q0, qd0, dt=2e-4, steps=200)
    assert np.abs(q1 - q0).max() > 0.02  # it really moved
    kinetic, potential = dyn.energy(q1, qd1)
    assert abs(kinetic + potential - e0) <= 1e-9 * max(kinetic, 1e-6)


def test_rotor_coupling_vanishes_without_carrier_rotation():
    """
    Rotors 1 and 2 ride on links that do not rotate.

    Moving only the insertion and the plane joint, no joint feels a coupling term.
    """
    qd = np.zeros(N)
    qd[:2] = [0.01, 1.0]
    qdd = np.zeros(N)
    qdd[:2] = [0.1, 5.0]
    tau = rotor_coupling_torque(ROBOT, np.array([0.001, 0.3, 0.2, 0.1, 0.0, -0.1]), qd, qdd)
    assert np.abs(tau).max() <= 1e-22


@pytest.mark.parametrize('call, reason', [
    (lambda d: d.rnea(np.zeros(5), np.zeros(6), np.zeros(6)), 'length_mismatch'),
    (lambda d: d.rnea(np.zeros(6), np.zeros(7), np.zeros(6)), 'length_mismatch'),
    (lambda d: d.rnea(np.zeros(6), np.zeros(6), [0, 0, np.nan, 0, 0, 0]), 'non_finite'),
    (lambda d: d.rnea([0, np.inf, 0, 0, 0, 0], np.zeros(6), np.zeros(6)), 'non_finite'),
    (lambda d: d.rnea([0.003, 0, 0, 0, 0, 0], np.zeros(6), np.zeros(6)), 'outside_limits'),
    (lambda d: d.gravity([0, 0, 0, 2.5, 0, 0]), 'outside_limits'),
    (lambda d: d.rnea(np.zeros(6), np.zeros(6), np.zeros(6), tip_wrench=np.zeros(3)),
     'length_mismatch'),
    (
        lambda d: d.aba(np.zeros(6), np.zeros(6), np.zeros(6), tip_wrench=[np.nan] * 6),
        'non_finite'),
    (lambda d: d.rnea_batch(np.zeros((3, 6)), np.zeros((2, 6)), np.zeros((3, 6))),
     'length_mismatch'),
    (lambda d: d.rnea_batch(np.zeros(6), np.zeros(6), np.zeros(6)), 'length_mismatch'),
    (lambda d: d.terms_batch(np.zeros((2, 6)), np.zeros((2, 6)), np.full((2, 6), np.nan)),
     'non_finite'),
])
def test_bad_input_raises_with_reason(dyn, call, reason):
    with pytest.raises(DynamicsInputError) as err:
        call(dyn)
    assert err.value.reason == reason and str(err.value)


def test_gravity_parameter_changes_the_load():
    upside_down = Dynamics(gravity_world=-ROBOT.gravity_world)
    np.testing.assert_allclose(upside_down.gravity(np.zeros(N)), -Dynamics().gravity(np.zeros(N)),
                               atol=1e-15)
    with pytest.raises(DynamicsInputError):
        Dynamics(gravity_world=[0, 0])
