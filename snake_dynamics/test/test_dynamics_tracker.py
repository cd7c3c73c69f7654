"""Limit-respecting tracker and the simulated robot (both modes), without rclpy."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from snake_description import default_model
from snake_dynamics.dynamics import Dynamics
from snake_dynamics.reference import newton_euler
from snake_dynamics.simulator import SimulatedRobot
from snake_dynamics.tracker import LimitedTracker, stopping_speed

ROBOT = default_model()
N = ROBOT.n_joints
REL = 1e-9  # rounding allowance on the limits


def _braking_distance(v, a, dt):
    """Distance of one step at speed v then braking by a*dt per step (simulated, independent)."""
    total = 0.0
    while v > 0:
        total += v * dt
        v -= a * dt
    return total


def test_stopping_speed_is_the_largest_speed_that_stops_in_time():
    rng = np.random.default_rng(21)
    for _ in range(300):
        a, dt = rng.uniform(0.05, 20), rng.choice([0.001, 0.002, 0.01])
        D = rng.uniform(0, 1) ** 3 * a  # from far below one step to many steps
        v = float(stopping_speed(D, a, dt))
        assert _braking_distance(v, a, dt) <= D * (1 + 1e-9) + 1e-15
        assert _braking_distance(v * (1 + 1e-6) + 1e-12, a, dt) > D
    assert stopping_speed(0.0, 1.0, 0.01) == 0.0


def _check_limits(q, v, dt, lower, upper, vmax, amax):
    """Independent check of a state stream: positions in limits, speeds, accelerations and
    position steps consistent with the limits."""
    q, v = np.asarray(q), np.asarray(v)
    assert np.all(q >= lower - 1e-12) and np.all(q <= upper + 1e-12)
    assert np.all(np.abs(v) <= vmax * (1 + REL))
    assert np.all(np.abs(np.diff(q, axis=0)) <= vmax * dt * (1 + REL) + 1e-15)
    assert np.all(np.abs(np.diff(v, axis=0)) <= amax * dt * (1 + REL))
    assert np.all(np.abs(np.diff(q, n=2, axis=0)) <= amax * dt * dt * (1 + 1e-6) + 1e-15)


@pytest.mark.parametrize('dt', [0.01, 0.002])
def test_random_setpoint_streams_never_exceed_the_limits(dt):
    rng = np.random.default_rng(22)
    tracker = LimitedTracker(ROBOT.lower, ROBOT.upper, ROBOT.velocity_limit, ROBOT.acceleration_limit, dt,
                             np.zeros(N))
    qs, vs = [tracker.q.copy()], [tracker.v.copy()]
    span = ROBOT.upper - ROBOT.lower
    target, velocity = np.zeros(N), None
    for k in range(int(8 / dt)):
        if rng.random() < 0.05:  # a new setpoint, often outside the limits, sometimes with velocities
            target = rng.uniform(ROBOT.lower - 0.3 * span, ROBOT.upper + 0.3 * span)
            velocity = rng.uniform(-3, 3, N) * ROBOT.velocity_limit if rng.random() < 0.5 else None
        state = tracker.step(target, velocity)
        qs.append(state.q), vs.append(state.v)
    qs, vs = np.array(qs), np.array(vs)
    _check_limits(qs, vs, dt, ROBOT.lower, ROBOT.upper, ROBOT.velocity_limit, ROBOT.acceleration_limit)
    assert np.any(np.isclose(qs, ROBOT.upper)) and np.any(np.isclose(np.abs(vs), ROBOT.velocity_limit))


def test_reaches_a_setpoint_exactly_near_the_time_optimum_and_holds():
    dt = 0.01
    tracker = LimitedTracker(ROBOT.lower, ROBOT.upper, ROBOT.velocity_limit, ROBOT.acceleration_limit, dt,
                             np.zeros(N))
    target = np.array([0.0015, 1.0, -0.5, 0.05, 2.0, -2.3])
    arrived = np.full(N, -1)
    for k in range(1, 400):
        state = tracker.step(target)
        done = (state.q == target) & (state.v == 0)
        arrived[(arrived < 0) & done] = k
    assert np.all(arrived > 0)
    assert np.array_equal(tracker.q, target) and np.all(tracker.v == 0)
    # Continuous time-optimal rest-to-rest time: triangular or trapezoidal velocity profile.
    D, v, a = np.abs(target), ROBOT.velocity_limit, ROBOT.acceleration_limit
    t_opt = np.where(D > v * v / a, D / v + v / a, 2 * np.sqrt(D / a))
    assert np.all(arrived * dt <= t_opt + 3 * dt) and np.all(arrived * dt >= t_opt - dt)


def test_initial_position_outside_the_limits_is_clamped():
    tracker = LimitedTracker(ROBOT.lower, ROBOT.upper, ROBOT.velocity_limit, ROBOT.acceleration_limit, 0.01,
                             np.array([-1.0, 4.0, 0, 0, 0, 0]))
    np.testing.assert_array_equal(tracker.q[:2], [ROBOT.lower[0], ROBOT.upper[1]])
    with pytest.raises(ValueError):
        LimitedTracker(ROBOT.lower, ROBOT.upper, ROBOT.velocity_limit, ROBOT.acceleration_limit, 0.01, [np.nan] * N)


@pytest.fixture(scope='module')
def dyn():
    return Dynamics()


def test_kinematic_robot_effort_is_the_motion_torque(dyn):
    robot = SimulatedRobot(dyn, 'kinematic', 0.01, np.zeros(N))
    target = np.array([0.001, 0.5, 0.5, -0.5, 0.3, 0.2])
    previous_v = np.zeros(N)
    for _ in range(30):
        state = robot.step(target)
        a = (state.v - previous_v) / 0.01
        np.testing.assert_allclose(state.a, a, atol=1e-12)
        expected = newton_euler(ROBOT, state.q, state.v, a, rotor_coupling=False)
        np.testing.assert_allclose(state.effort, expected, atol=1e-12)
        previous_v = state.v


def _cycloid(q0, q1, T, t):
    """docs/robot.md's cycloidal law, by hand."""
    s = np.clip(t / T, 0, 1)
    pos = q0 + (q1 - q0) * (s - np.sin(2 * np.pi * s) / (2 * np.pi))
    vel = (q1 - q0) * (1 - np.cos(2 * np.pi * s)) / T if 0 <= t <= T else 0 * q0
    return pos, vel


@pytest.mark.parametrize('period', [0.01, 0.002])
def test_dynamic_robot_tracks_a_cycloidal_step(dyn, period):
    robot = SimulatedRobot(dyn, 'dynamic', period, np.zeros(N))
    assert robot.physics_rate >= 1000
    q1, T = np.array([0.0015, 0.8, 0.6, -0.6, 0.4, 0.3]), 1.0  # peak speed 1.6 rad/s, accel 5 rad/s^2
    errors = []
    for k in range(1, int(1.5 / period) + 1):
        start_q, start_v = _cycloid(np.zeros(N), q1, T, (k - 1) * period)
        state = robot.step(start_q, start_v)
        errors.append(np.abs(state.q - _cycloid(np.zeros(N), q1, T, k * period)[0]))
    errors = np.array(errors)
    assert errors.max() < 0.01  # rad / m
    assert errors[-1].max() < 1e-5  # settled on the final setpoint
    # Holding still: the effort is the gravity load, by the reference recursion.
    np.testing.assert_allclose(state.effort, newton_euler(ROBOT, q1, np.zeros(N), np.zeros(N)), atol=1e-6)


def test_dynamic_robot_stops_at_hard_stops(dyn):
    robot = SimulatedRobot(dyn, 'dynamic', 0.01, np.zeros(N), kp=4e4, kd=400)
    for _ in range(100):
        state = robot.step(ROBOT.upper)
        assert np.all(state.q <= ROBOT.upper) and np.all(state.q >= ROBOT.lower)


def test_bad_settings_raise(dyn):
    with pytest.raises(ValueError):
        SimulatedRobot(dyn, 'teleport', 0.01, np.zeros(N))
    with pytest.raises(ValueError):
        SimulatedRobot(dyn, 'dynamic', 0.01, np.zeros(N), kp=0)
    with pytest.raises(ValueError):
        SimulatedRobot(dyn, 'kinematic', 0.0, np.zeros(N))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2 ** 32 - 1), dt=st.sampled_from([0.001, 0.002, 0.01, 0.05]),
       vmax=st.floats(0.001, 5.0), amax=st.floats(0.01, 50.0), span=st.floats(1e-4, 3.0))
def test_limits_hold_for_any_limits_and_setpoints(seed, dt, vmax, amax, span):
    """Any limits, any step, any setpoint stream (jumps, velocities, outside the range)."""
    rng = np.random.default_rng(seed)
    lower, upper = np.array([-span / 2]), np.array([span / 2])
    tracker = LimitedTracker(lower, upper, [vmax], [amax], dt, rng.uniform(lower, upper))
    qs, vs = [tracker.q.copy()], [tracker.v.copy()]
    target, velocity = upper, None
    for _ in range(300):
        if rng.random() < 0.1:
            target = rng.uniform(lower - span, upper + span)
            velocity = rng.uniform(-3 * vmax, 3 * vmax, 1) if rng.random() < 0.5 else None
        state = tracker.step(target, velocity)
        qs.append(state.q), vs.append(state.v)
    _check_limits(np.array(qs), np.array(vs), dt, lower, upper, np.array([vmax]), np.array([amax]))
