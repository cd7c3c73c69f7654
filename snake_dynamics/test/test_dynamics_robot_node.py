"""robot_node in process: private context, the node plus a probe on one executor."""
import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from snake_description import default_model
from snake_dynamics.reference import newton_euler
from snake_dynamics.robot_node import RobotNode
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import ERROR, status_level, status_values, WARN
from snake_msgs_bridge.joint_state import arrays_to_joint_state
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.testing.probe import Probe
from snake_msgs_bridge.testing.stamp_seconds import stamp_seconds

ROBOT = default_model()
NAMES = list(ROBOT.joint_names)
N = ROBOT.n_joints


@pytest.fixture
def start():
    """Return a maker of robot nodes: params -> (probe, node), all torn down after the test."""
    made = []

    def make(**params):
        probe = Probe('robot_probe')
        node = RobotNode(context=probe.context,
                         parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        probe.add_node(node)
        made.append((probe, node))
        return probe, node

    yield make
    for probe, node in made:
        node.destroy_node()
        probe.close()


def _q(msg):
    return np.array(msg.position)


def _command(probe, q, names=NAMES, velocity=None, stamp_ns=1):
    probe.publish(topics.JOINT_COMMAND,
                  arrays_to_joint_state(names, q, velocity=velocity, stamp_ns=stamp_ns))


def _settle(probe, states, target, timeout=10.0):
    return probe.spin_until(lambda: states and np.array_equal(_q(states[-1]), target)
                            and not np.any(states[-1].velocity), timeout)


def test_publishes_full_states_from_the_initial_pose_with_gravity_effort(start):
    q0 = [0.001, 0.4, 0.3, -0.2, 0.1, 0.0]
    probe, _ = start(initial_positions=q0)
    states = probe.subscribe(topics.JOINT_STATES)
    assert probe.spin_until(lambda: len(states) >= 5, timeout=10.0)
    msg = states[-1]
    assert list(msg.name) == NAMES and len(msg.velocity) == N and len(msg.effort) == N
    np.testing.assert_array_equal(_q(msg), q0)
    np.testing.assert_allclose(msg.effort, newton_euler(ROBOT, q0, np.zeros(N), np.zeros(N)),
                               atol=1e-12)
    stamps = [time_to_ns(m.header.stamp) for m in states]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))


def test_follows_a_command_matched_by_name_and_holds_it(start):
    probe, node = start()
    states = probe.subscribe(topics.JOINT_STATES)
    assert probe.wait_for_subscribers(topics.JOINT_COMMAND)
    target = np.array([0.002, -0.3, 0.4, 0.2, -0.1, 0.25])
    order = [4, 1, 0, 5, 3, 2]
    _command(probe, target[order], names=[NAMES[k] for k in order])
    assert _settle(probe, states, target), _q(states[-1])
    count = len(states)
    probe.spin_until(lambda: len(states) >= count + 20, timeout=10.0)
    assert all(np.array_equal(_q(m), target) for m in states[count:])


def _independent_limit_check(states, period):
    """
    From published states only: positions inside the limits.

    Speed and acceleration bounds on consecutive states (pairs across a dropped message are
    skipped).
    """
    q = np.array([_q(m) for m in states])
    v = np.array([m.velocity for m in states])
    t = stamp_seconds(states)
    assert np.all(q >= ROBOT.lower) and np.all(q <= ROBOT.upper)
    assert np.all(np.abs(v) <= ROBOT.velocity_limit * (1 + 1e-9))
    # The node steps its fixed period per message; a gap in the stamps means a lost message.
    consecutive = np.diff(t) < 1.5 * period
    assert consecutive.mean() > 0.9
    dq, dv = np.diff(q, axis=0)[consecutive], np.diff(v, axis=0)[consecutive]
    assert np.all(np.abs(dq) <= ROBOT.velocity_limit * period * (1 + 1e-9))
    assert np.all(np.abs(dv) <= ROBOT.acceleration_limit * period * (1 + 1e-9))
    both = consecutive[1:] & consecutive[:-1]
    d2q = np.diff(q, n=2, axis=0)[both]
    assert np.all(np.abs(d2q) <= ROBOT.acceleration_limit * period ** 2 * (1 + 1e-6) + 1e-15)


def test_random_setpoint_stream_never_exceeds_the_limits(start):
    rate = 100.0
    probe, _ = start(publish_rate=rate)
    states = probe.subscribe(topics.JOINT_STATES)
    assert probe.wait_for_subscribers(topics.JOINT_COMMAND)
    rng = np.random.default_rng(31)
    span = ROBOT.upper - ROBOT.lower
    for k in range(40):  # about 4 s of commands, some outside the limits, some with velocities
        q = rng.uniform(ROBOT.lower - 0.2 * span, ROBOT.upper + 0.2 * span)
        velocity = rng.uniform(-2, 2, N) * ROBOT.velocity_limit if k % 3 == 0 else None
        _command(probe, q, velocity=velocity, stamp_ns=k + 1)
        probe.spin_for(0.1)
    assert len(states) > 200
    _independent_limit_check(states, 1.0 / rate)
    v = np.array([m.velocity for m in states])
    assert np.abs(v).max(axis=0)[1:].min() > 0.5  # the revolute joints really moved fast


def test_limit_parameters_override_the_model(start):
    slow = (ROBOT.velocity_limit / 4).tolist()
    probe, _ = start(velocity_limits=slow,
                     acceleration_limits=(ROBOT.acceleration_limit / 2).tolist())
    states = probe.subscribe(topics.JOINT_STATES)
    assert probe.wait_for_subscribers(topics.JOINT_COMMAND)
    target = np.array([0.002, 0.6, -0.6, 0.6, -0.6, 0.6])
    _command(probe, target)
    assert _settle(probe, states, target), _q(states[-1])
    v = np.abs([m.velocity for m in states])
    assert np.all(v <= np.array(slow) * (1 + 1e-9)) and np.allclose(v.max(axis=0), slow)


def test_setpoint_outside_the_limits_is_clamped_and_reported(start):
    probe, _ = start()
    states, status = probe.subscribe(topics.JOINT_STATES), probe.subscribe(topics.ROBOT_STATUS)
    assert probe.wait_for_subscribers(topics.JOINT_COMMAND)
    _command(probe, [0.01, 0.2, 3.0, 0.0, 0.0, -0.1], stamp_ns=77)
    assert probe.spin_until(lambda: status, timeout=10.0)
    assert status_level(status[0]) == WARN and time_to_ns(status[0].header.stamp) == 77
    values = status_values(status[0])
    assert values['reason'] == 'clamped_to_limits' and values['joints'] == 'insertion,bend_1'
    target = np.array([ROBOT.upper[0], 0.2, ROBOT.upper[2], 0.0, 0.0, -0.1])
    assert _settle(probe, states, target), _q(states[-1])


def _holding(start):
    """Start a robot settled on a good setpoint: (probe, states, statuses, that setpoint)."""
    probe, _ = start()
    states, status = probe.subscribe(topics.JOINT_STATES), probe.subscribe(topics.ROBOT_STATUS)
    assert probe.wait_for_subscribers(topics.JOINT_COMMAND)
    good = np.array([0.0, 0.3, 0.0, 0.0, 0.0, 0.0])
    _command(probe, good)
    assert _settle(probe, states, good)
    return probe, states, status, good


def _still_holding(probe, states, good):
    """Assert the robot goes on publishing, at `good` (it never jumped)."""
    count = len(states)
    assert probe.spin_until(lambda: len(states) >= count + 10, timeout=10.0)  # still serving
    assert all(np.array_equal(_q(m), good) for m in states[count:])  # never jumped


@pytest.mark.parametrize('msg, reason', [
    (JointState(name=NAMES, position=[0.0, float('nan'), 0, 0, 0, 0]), 'non_finite'),
    (JointState(name=NAMES, position=[0.0, 0.1, 0, 0, 0, 0],
                velocity=[0.0, float('inf'), 0, 0, 0, 0]),
     'non_finite'),
    (JointState(name=NAMES[:5], position=[0.0] * 5), 'missing_joint'),
    (JointState(name=NAMES[:5] + ['elbow'], position=[0.0] * 6), 'unknown_joint'),
    (JointState(name=NAMES, position=[0.0] * 4), 'length_mismatch'),
    (JointState(name=NAMES), 'missing_field'),
])
def test_bad_setpoints_are_ignored_and_reported(start, msg, reason):
    probe, states, status, good = _holding(start)
    msg.header.stamp.sec = 5
    probe.publish(topics.JOINT_COMMAND, msg)
    assert probe.spin_until(lambda: status, timeout=10.0)
    assert status_level(status[0]) == ERROR and status_values(status[0])['reason'] == reason
    assert time_to_ns(status[0].header.stamp) == 5_000_000_000
    _still_holding(probe, states, good)


@pytest.mark.parametrize('raw', [b'\x00\x01\x00\x00' + bytes(5), b'\x05\x05\x00\x00' + bytes(40)])
def test_bytes_that_hold_no_joint_state_are_ignored_and_reported(start, raw):
    """Commands are taken raw: garbage bytes get ERROR 'bad_cdr' and the robot holds."""
    probe, states, status, good = _holding(start)
    probe.publisher(topics.JOINT_COMMAND).publish(raw)
    assert probe.spin_until(lambda: status, timeout=10.0)
    assert status_level(status[0]) == ERROR and status_values(status[0])['reason'] == 'bad_cdr'
    _still_holding(probe, states, good)
    moved = np.array([0.001, -0.2, 0.1, 0.0, 0.0, 0.0])
    _command(probe, moved, stamp_ns=2)
    assert _settle(probe, states, moved)   # and it follows the next good command


def test_command_velocity_moves_the_setpoint_then_the_robot_holds(start):
    probe, _ = start(velocity_timeout=0.2)
    states = probe.subscribe(topics.JOINT_STATES)
    assert probe.wait_for_subscribers(topics.JOINT_COMMAND)
    velocity = np.array([0.0, 0.5, 0.0, 0.0, 0.0, 0.0])
    _command(probe, np.zeros(N), velocity=velocity)
    # The setpoint moves on at 0.5 rad/s for 0.2 s, then freezes at 0.1 rad.
    assert probe.spin_until(lambda: states and abs(states[-1].position[1] - 0.1) < 1e-12
                            and states[-1].velocity[1] == 0.0, timeout=10.0), _q(states[-1])


def test_dynamic_mode_follows_and_holds_against_gravity(start):
    probe, node = start(mode='dynamic', publish_rate=100.0)
    assert node.sim.physics_rate >= 1000
    states = probe.subscribe(topics.JOINT_STATES)
    assert probe.wait_for_subscribers(topics.JOINT_COMMAND)
    target = np.array([0.001, 1.2, 0.3, -0.3, 0.2, 0.0])
    _command(probe, target)
    assert probe.spin_until(lambda: states and np.abs(_q(states[-1]) - target).max() < 1e-6
                            and np.abs(states[-1].velocity).max() < 1e-5,
                            timeout=15.0), _q(states[-1])
    np.testing.assert_allclose(states[-1].effort,
                               newton_euler(ROBOT, target, np.zeros(N), np.zeros(N)), atol=1e-5)


def test_bad_parameters_are_refused():
    probe = Probe('robot_probe_bad')
    try:
        with pytest.raises(ValueError):
            RobotNode(context=probe.context,
                      parameter_overrides=[Parameter('initial_positions', value=[0.0] * 3)])
        with pytest.raises(ValueError):
            RobotNode(context=probe.context,
                      parameter_overrides=[Parameter('mode', value='teleport')])
    finally:
        probe.close()
