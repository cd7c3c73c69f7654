"""
teleop_node in process, driving the simulated robot_node.

teleop_node in process, driving the simulated robot_node: the tip (FK of /joint_states) follows a
constant Twist at the commanded speed, stops at an obstacle's margin, stops on the command timeout;
bad commands are ignored and reported.
"""
from geometry_msgs.msg import PointStamped, Twist, TwistStamped, Vector3
import numpy as np
import pytest
from rclpy.parameter import Parameter
from snake_description import default_model
from snake_description.kinematics import joint_positions, tip_position
from snake_dynamics.robot_node import RobotNode
from snake_kinematics.geometric import solve
from snake_msgs_bridge import topics
from snake_msgs_bridge.cdr_joint_state import JointStateEncoder
from snake_msgs_bridge.diagnostics import ERROR, OK, status_level, status_values, WARN
from snake_msgs_bridge.joint_state import joint_state_to_arrays
from snake_msgs_bridge.markers import specs_to_marker_array
from snake_msgs_bridge.node_inputs import raw_positions_or_log
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.testing.probe import Probe
from snake_msgs_bridge.testing.stamp_seconds import stamp_seconds
from snake_planner import teleop_node
from snake_planner.obstacle_markers import obstacle_to_spec
from snake_planner.obstacles import Obstacle
from snake_planner.teleop_node import TeleopNode

MODEL = default_model()
START_TIP = np.array([0.25, 0.03, 0.16])
Q0 = solve(MODEL, START_TIP, seed=np.zeros(6), insertion=0.0).q


@pytest.fixture
def rig(request):
    """Probe + robot_node (starting at Q0) + teleop_node on one executor; params via marker."""
    teleop_params = getattr(request, 'param', {})
    probe = Probe('teleop_probe')
    robot = RobotNode(context=probe.context, parameter_overrides=[
        Parameter('initial_positions', Parameter.Type.DOUBLE_ARRAY, Q0.tolist())])
    teleop = TeleopNode(context=probe.context, parameter_overrides=[
        Parameter(k, value=v) for k, v in teleop_params.items()])
    probe.add_node(robot)
    probe.add_node(teleop)
    states = []
    probe.node.create_subscription(topics.JOINT_STATES.msg_class, topics.JOINT_STATES.name,
                                   states.append, topics.JOINT_STATES.qos)
    statuses = probe.subscribe(topics.TELEOP_STATUS)
    commands = probe.subscribe(topics.JOINT_COMMAND)
    assert probe.wait_for_subscribers(topics.TELEOP_CMD_VEL_STAMPED if teleop_params.get('stamped')
                                      else topics.TELEOP_CMD_VEL)
    assert probe.spin_until(lambda: len(states) >= 2, timeout=10.0)
    yield probe, states, statuses, commands
    teleop.destroy_node()
    robot.destroy_node()
    probe.close()


def stream(probe, msg, duration, topic=topics.TELEOP_CMD_VEL, period=0.02):
    """Publish msg every `period` s for `duration` s (a teleop_twist_keyboard-like stream)."""
    timer = probe.node.create_timer(period, lambda: probe.publish(topic, msg))
    probe.spin_for(duration)
    probe.node.destroy_timer(timer)


def tips_and_times(states):
    q = np.array([joint_state_to_arrays(m, MODEL.joint_names).position for m in states])
    t = stamp_seconds(states)
    return tip_position(MODEL, q), t, q


@pytest.mark.parametrize('rig', [{'command_timeout': 0.5}], indirect=True)
def test_constant_twist_moves_the_tip_at_the_commanded_speed(rig):
    probe, states, _, _ = rig
    start = len(states)
    stream(probe, Twist(linear=Vector3(x=0.01)), 2.5)
    tips, t, _ = tips_and_times(states[start:])
    # steady part: after the start ramp, while the stream still runs (2 s, so that a stall of
    # the loaded machine inside the window does not bias the fit)
    window = (t > t[0] + 0.3) & (t < t[0] + 2.3)
    assert window.sum() >= 20
    vx, _ = np.polyfit(t[window], tips[window, 0], 1)
    assert abs(vx - 0.01) <= 0.05 * 0.01, vx
    drift = tips[window, 1:] - tips[window, 1:].mean(axis=0)
    assert np.abs(drift).max() < 5e-4   # straight along x (sub-mm, even through executor stalls)


def publish_sphere_ahead(probe):
    """Publish one sphere 12 mm ahead of the start tip along +x (m, base_link); return it."""
    center, radius = START_TIP + [0.012, 0.0, 0.0], 0.004
    pose = np.eye(4)
    pose[:3, 3] = center
    obstacles = [Obstacle(1, 'sphere', pose, dims=[radius])]
    probe.publish(topics.OBSTACLES, specs_to_marker_array([obstacle_to_spec(o) for o in obstacles],
                                                          1, 'base_link'))
    probe.spin_for(0.3)
    return center, radius, obstacles


def test_commands_into_an_obstacle_stop_at_the_margin(rig):
    probe, states, statuses, commands = rig
    center, radius, obstacles = publish_sphere_ahead(probe)
    stream(probe, Twist(linear=Vector3(x=0.02)), 2.0)
    assert probe.spin_until(
        lambda: any(status_values(s)['reason'] == 'clearance' for s in statuses), timeout=5.0)
    probe.spin_for(0.3)

    def clearance(msgs):
        """Independent check: link segments (frame origins) against the sphere, by hand."""
        _, _, q = tips_and_times(msgs)
        pts = joint_positions(MODEL, q)
        a, b = pts[:, :-1], pts[:, 1:]
        ab = b - a
        s = np.clip(np.einsum('knj,knj->kn', center - a, ab) / np.einsum('knj,knj->kn', ab, ab),
                    0.0, 1.0)
        d = np.linalg.norm(center - (a + s[..., None] * ab), axis=2).min(axis=1)
        return d - radius - MODEL.link_radius

    commanded, reached = clearance(commands), clearance(states)
    assert commanded.min() >= MODEL.clearance_margin - 1e-9, commanded.min()
    assert commanded[-1] <= MODEL.clearance_margin + 2e-3          # it went up to the margin
    # the robot follows; robot_node extrapolates a command's velocity until the next one, so an
    # executor stall on a loaded machine can carry it a little further than the setpoints
    assert reached.min() >= MODEL.clearance_margin - 1e-3, reached.min()


def check_status_stream(statuses, commands, tolerance=1e-5):
    """
    Check that the status tells the truth about the setpoints.

    'idle' (and 'planning') only at OK; no 'stopped' message while the tip moved by more than
    the target tolerance between the last two setpoints before it (their FK, not the core's).
    """
    assert commands
    stamps = np.array([time_to_ns(m.header.stamp) for m in commands])
    tips, _, _ = tips_and_times(commands)
    stopped = 0
    for s in statuses:
        reason, level = status_values(s)['reason'], status_level(s)
        if reason in ('idle', 'planning'):
            assert level == OK, (reason, level, s.status[0].message)
        if 'stopped' not in s.status[0].message:
            continue
        stopped += 1
        before = np.nonzero(stamps <= time_to_ns(s.header.stamp))[0]
        if len(before) >= 2:
            step = np.linalg.norm(tips[before[-1]] - tips[before[-2]])
            assert step <= tolerance, (reason, s.status[0].message, step)
    return stopped


def test_status_never_says_idle_while_commanded_nor_stopped_while_moving(rig):
    probe, states, statuses, commands = rig
    center, radius, obstacles = publish_sphere_ahead(probe)
    stream(probe, Twist(linear=Vector3(x=0.02)), 1.5)      # into the obstacle: clearance
    probe.spin_for(0.5)
    target = PointStamped()
    target.header.frame_id = 'base_link'
    target.point.x, target.point.y, target.point.z = (START_TIP + [0.0, 0.0, -0.004]).tolist()
    n = len(statuses)
    probe.publish(topics.TELEOP_TARGET, target)            # a target from rest
    assert probe.spin_until(lambda: len(statuses) > n + 1 and status_values(
        statuses[-1])['reason'] == 'idle', timeout=10.0)
    reasons = [status_values(s)['reason'] for s in statuses]
    assert 'clearance' in reasons
    check_status_stream(statuses, commands)
    # the last word is idle only once nothing is commanded: the target was reached
    tips, _, _ = tips_and_times(commands[-1:])
    assert np.linalg.norm(tips[0] - START_TIP - [0.0, 0.0, -0.004]) < 1e-4


def test_an_unreachable_goal_ends_warn_unreachable_and_stays(rig):
    probe, states, statuses, commands = rig
    target = PointStamped()
    target.header.frame_id = 'base_link'
    target.point.x, target.point.y, target.point.z = 0.4, 0.03, 0.16     # out of reach
    probe.publish(topics.TELEOP_TARGET, target)

    def stopped_short():
        return statuses and 'stopped short of the goal' in statuses[-1].status[0].message
    assert probe.spin_until(stopped_short, timeout=20.0)
    n = len(statuses)
    probe.spin_for(0.6)                                  # at rest: the reason stays
    for s in statuses[n - 1:]:
        assert status_values(s)['reason'] == 'unreachable' and status_level(s) == WARN
    tips, _, _ = tips_and_times(commands[-1:])
    assert np.linalg.norm(tips[0] - [0.4, 0.03, 0.16]) > 0.05      # stopped short
    check_status_stream(statuses, commands)


def target_with_a_silent_obstacle_source(probe):
    """
    Put an obstacle publisher in the graph that sends no set; command a target near the start.

    Returns the goal (3,) m in base_link.
    """
    probe.publisher(topics.OBSTACLES)
    assert probe.spin_until(lambda: probe.node.count_publishers(topics.OBSTACLES.name) >= 1,
                            timeout=5.0)
    goal = START_TIP + [-0.004, 0.003, 0.002]
    target = PointStamped()
    target.header.frame_id = 'base_link'
    target.point.x, target.point.y, target.point.z = (float(v) for v in goal)
    probe.publish(topics.TELEOP_TARGET, target)
    return goal


def test_a_publisher_the_subscription_matched_holds_a_target_while_the_graph_lacks_it(rig):
    """On a loaded machine the graph can lag the data path: a matched publisher holds too."""
    probe, states, statuses, commands = rig
    teleop, = [n for n in probe.executor.get_nodes() if n.get_name() == 'teleop_node']
    teleop.count_publishers = lambda topic_name: 0     # its graph without obstacle_node yet
    publisher = probe.publisher(topics.OBSTACLES)
    assert probe.spin_until(lambda: publisher.get_subscription_count() >= 1, timeout=5.0)
    target_with_a_silent_obstacle_source(probe)
    assert probe.spin_until(lambda: statuses, timeout=5.0)
    probe.spin_for(0.5)
    assert [status_values(s)['reason'] for s in statuses] == ['no_obstacles']
    assert not commands, 'moved before the obstacles were known'


def test_a_target_waits_for_the_first_obstacle_set_while_a_publisher_is_up(rig):
    probe, states, statuses, commands = rig
    goal = target_with_a_silent_obstacle_source(probe)
    assert probe.spin_until(lambda: statuses, timeout=5.0)
    probe.spin_for(0.5)
    assert [(status_values(s)['reason'], status_level(s)) for s in statuses] == [
        ('no_obstacles', WARN)]
    assert not commands, 'moved before the obstacles were known'
    publish_sphere_ahead(probe)   # the set arrives: the held target is approached
    assert probe.spin_until(
        lambda: commands and np.linalg.norm(tips_and_times(commands[-1:])[0][0] - goal) < 1e-4,
        timeout=20.0)
    assert status_values(statuses[1])['reason'] == 'planning'


def test_a_publisher_that_sends_no_set_holds_a_target_only_obstacle_wait_s(rig):
    from snake_planner.teleop_node import OBSTACLE_WAIT_S
    probe, states, statuses, commands = rig
    target_with_a_silent_obstacle_source(probe)
    assert probe.spin_until(lambda: commands and len(statuses) >= 3,
                            timeout=OBSTACLE_WAIT_S + 5.0)
    reasons = [status_values(s)['reason'] for s in statuses]
    assert reasons[:3] == ['no_obstacles', 'no_obstacles', 'planning'], reasons
    held = (time_to_ns(statuses[1].header.stamp) - time_to_ns(statuses[0].header.stamp)) * 1e-9
    assert OBSTACLE_WAIT_S <= held < OBSTACLE_WAIT_S + 1.0, held
    assert 'moving without obstacles' in statuses[1].status[0].message


@pytest.mark.parametrize('rig', [{'require_obstacles': True}], indirect=True)
def test_require_obstacles_holds_a_target_with_no_publisher_until_cleared_live(rig):
    """No obstacle publisher at all: require_obstacles holds, beyond OBSTACLE_WAIT_S too."""
    from snake_planner.teleop_node import OBSTACLE_WAIT_S
    probe, states, statuses, commands = rig
    assert probe.node.count_publishers(topics.OBSTACLES.name) == 0
    goal = START_TIP + [-0.004, 0.003, 0.002]
    target = PointStamped()
    target.header.frame_id = 'base_link'
    target.point.x, target.point.y, target.point.z = goal.tolist()
    probe.publish(topics.TELEOP_TARGET, target)
    assert probe.spin_until(lambda: statuses, timeout=5.0)
    probe.spin_for(OBSTACLE_WAIT_S + 0.5)
    assert [status_values(s)['reason'] for s in statuses] == ['no_obstacles']
    assert 'require_obstacles' in statuses[0].status[0].message
    assert not commands, 'moved before the obstacles were known'
    teleop, = [n for n in probe.executor.get_nodes() if n.get_name() == 'teleop_node']
    result, = teleop.set_parameters([Parameter('require_obstacles', value=False)])   # live
    assert result.successful, result.reason
    assert probe.spin_until(   # no publisher known: the held target is approached at once
        lambda: commands and np.linalg.norm(tips_and_times(commands[-1:])[0][0] - goal) < 1e-4,
        timeout=20.0)


def test_require_obstacles_set_after_an_ended_wait_holds_the_next_target(rig):
    """The 5 s wait for a silent publisher ends; require_obstacles set then still holds."""
    from snake_planner.teleop_node import OBSTACLE_WAIT_S
    probe, states, statuses, commands = rig
    goal = target_with_a_silent_obstacle_source(probe)
    assert probe.spin_until(
        lambda: commands and np.linalg.norm(tips_and_times(commands[-1:])[0][0] - goal) < 1e-4,
        timeout=OBSTACLE_WAIT_S + 20.0)
    assert probe.spin_until(lambda: status_values(statuses[-1])['reason'] == 'idle', 5.0)
    teleop, = [n for n in probe.executor.get_nodes() if n.get_name() == 'teleop_node']
    result, = teleop.set_parameters([Parameter('require_obstacles', value=True)])
    assert result.successful, result.reason
    n = len(statuses)
    target = PointStamped()
    target.header.frame_id = 'base_link'
    target.point.x, target.point.y, target.point.z = (START_TIP + [0.0, 0.0, -0.003]).tolist()
    sent_ns = probe.node.get_clock().now().nanoseconds
    probe.publish(topics.TELEOP_TARGET, target)
    assert probe.spin_until(lambda: len(statuses) > n, timeout=5.0)
    probe.spin_for(1.0)
    assert [status_values(s)['reason'] for s in statuses[n:]] == ['no_obstacles']
    assert 'require_obstacles' in statuses[n].status[0].message
    # (the first motion's last setpoints may still be arriving: told apart by their stamps)
    assert not [m for m in commands if time_to_ns(m.header.stamp) >= sent_ns], \
        'moved without an obstacle set'


def test_timeout_stops_the_robot(rig):
    probe, states, statuses, commands = rig
    stream(probe, Twist(linear=Vector3(z=-0.01)), 0.4)
    assert commands
    probe.spin_for(0.6)  # no commands: the teleop times out and stops
    n = len(commands)
    probe.spin_for(0.3)
    assert len(commands) == n                      # stopped publishing: at rest
    last = commands[-1]
    np.testing.assert_allclose(last.velocity, 0.0, atol=1e-9)
    reasons = [status_values(s)['reason'] for s in statuses]
    assert 'timeout' in reasons and reasons[-1] == 'idle'
    assert probe.spin_until(lambda: np.abs(states[-1].velocity).max() < 1e-9, timeout=5.0)


@pytest.mark.parametrize('rig', [{'stamped': True}], indirect=True)
def test_bad_commands_are_ignored_and_reported(rig):
    probe, states, statuses, commands = rig
    bad = TwistStamped()
    bad.header.frame_id = 'base_link'
    bad.twist.linear.x = float('nan')
    probe.publish(topics.TELEOP_CMD_VEL_STAMPED, bad)
    wrong = TwistStamped()
    wrong.header.frame_id = 'camera'
    wrong.twist.linear.x = 0.01
    probe.publish(topics.TELEOP_CMD_VEL_STAMPED, wrong)
    target = PointStamped()
    target.header.frame_id = 'base_link'
    target.point.y = float('inf')
    probe.publish(topics.TELEOP_TARGET, target)
    assert probe.spin_until(lambda: len(statuses) >= 3, timeout=5.0)
    probe.spin_for(0.3)
    # two topics: no order between them
    assert sorted(status_values(s)['reason'] for s in statuses) == ['non_finite', 'non_finite',
                                                                    'wrong_frame']
    assert all(status_level(s) == ERROR for s in statuses)
    assert not commands                              # nothing moved
    good = TwistStamped()
    good.header.frame_id = 'base_link'
    good.twist.linear.y = 0.01
    stream(probe, good, 0.3, topic=topics.TELEOP_CMD_VEL_STAMPED)
    assert commands                                  # still serving


def test_commands_before_any_joint_state_are_refused():
    with Probe('teleop_nostate_probe') as probe:
        teleop = TeleopNode(context=probe.context)
        probe.add_node(teleop)
        statuses = probe.subscribe(topics.TELEOP_STATUS)
        commands = probe.subscribe(topics.JOINT_COMMAND)
        assert probe.wait_for_subscribers(topics.TELEOP_CMD_VEL)
        probe.publish(topics.TELEOP_CMD_VEL, Twist(linear=Vector3(x=0.01)))
        assert probe.spin_until(lambda: statuses, timeout=5.0)
        probe.spin_for(0.2)
        teleop.destroy_node()
    assert status_values(statuses[0])['reason'] == 'no_joint_state'
    assert status_level(statuses[0]) == ERROR
    assert not commands


# a long timeout: a loaded machine's stream has gaps
@pytest.mark.parametrize('rig', [{'command_timeout': 1.0}], indirect=True)
def test_master_mode_follows_the_engaged_master_scaled(rig):
    from geometry_msgs.msg import PoseStamped
    from std_msgs.msg import Bool
    probe, states, statuses, commands = rig
    assert probe.wait_for_subscribers(topics.TELEOP_MASTER)
    assert probe.wait_for_subscribers(topics.TELEOP_CLUTCH)
    pose = PoseStamped()
    pose.header.frame_id = 'base_link'
    pose.pose.orientation.w = 1.0
    pose.pose.position.x = 0.3
    stream(probe, pose, 0.3, topic=topics.TELEOP_MASTER, period=0.005)    # released: nothing moves
    assert not commands
    # ... and is said once (before, samples before the first engage gave no status at all)
    assert probe.spin_until(lambda: statuses, 5.0)
    assert [status_values(s)['reason'] for s in statuses] == ['clutch_released']
    probe.publish(topics.TELEOP_CLUTCH, Bool(data=True))
    probe.spin_for(0.2)
    stream(probe, pose, 0.3, topic=topics.TELEOP_MASTER, period=0.005)    # engaged, still
    assert not commands
    pose.pose.position.x = 0.3 + 0.02                                    # 20 mm -> 4 mm of tip
    timer = probe.node.create_timer(0.005, lambda: probe.publish(topics.TELEOP_MASTER, pose))

    def moved():
        if not commands:
            return False
        last = joint_state_to_arrays(commands[-1], MODEL.joint_names).position
        return np.linalg.norm(tip_position(MODEL, last) - START_TIP - [0.004, 0.0, 0.0]) < 4e-5
    assert probe.spin_until(moved, 20.0)                                 # scaled to 1 %
    probe.node.destroy_timer(timer)
    wrong = PoseStamped()
    wrong.header.frame_id = 'camera'
    probe.publish(topics.TELEOP_MASTER, wrong)
    assert probe.spin_until(
        lambda: any(status_values(s)['reason'] == 'wrong_frame' for s in statuses), 5.0)


def test_a_held_target_the_resting_robot_is_moved_off_wakes_the_cycle(monkeypatch):
    """
    A robot at rest repeats its state (the same bytes but the stamp) and is then moved.

    While the cycle sleeps on a reached target, the repeats only count as arrivals
    (TeleopNode._on_joint_state: the full read is not called for them): no setpoint goes
    out, and /joint_states stay fresh. A state moved off the held target (bytes that differ)
    wakes the cycle, which drives the tip back to the target from the new pose.
    """
    full_reads = []

    def counted(*args, **kwargs):
        full_reads.append(1)
        return raw_positions_or_log(*args, **kwargs)

    monkeypatch.setattr(teleop_node, 'raw_positions_or_log', counted)
    encoder = JointStateEncoder(MODEL.joint_names, fields=('position',))
    held = {'q': Q0}
    with Probe('teleop_rest_probe') as probe:
        teleop = TeleopNode(context=probe.context, parameter_overrides=[
            Parameter('joint_state_timeout', value=0.5)])
        probe.add_node(teleop)
        commands = probe.subscribe(topics.JOINT_COMMAND)
        statuses = probe.subscribe(topics.TELEOP_STATUS)
        states = probe.publisher(topics.JOINT_STATES)
        timer = probe.node.create_timer(0.01, lambda: states.publish(
            encoder.encode(probe.node.get_clock().now().nanoseconds, held['q'])))
        assert probe.spin_until(lambda: full_reads, 10.0)
        assert probe.wait_for_subscribers(topics.TELEOP_TARGET)
        assert probe.wait_for_publishers(topics.TELEOP_STATUS)
        target = PointStamped()
        target.header.frame_id = topics.BASE_FRAME
        target.point.x, target.point.y, target.point.z = (float(v) for v in START_TIP)
        probe.publish(topics.TELEOP_TARGET, target)
        probe.spin_for(0.5)       # the target is where the tip is: nothing to do
        reads = len(full_reads)
        probe.spin_for(1.0)       # about 100 repeats, longer than joint_state_timeout
        assert len(full_reads) <= reads + 1, 'the repeats took the full read'
        # the repeats kept /joint_states fresh: the same target again is not refused as stale
        probe.publish(topics.TELEOP_TARGET, target)
        probe.spin_for(0.3)
        assert not commands, 'a reached target moved the robot'
        assert not [s for s in statuses if status_values(s)['reason'] == 'stale_joint_states']
        moved = Q0.copy()
        moved[2] += 0.05          # rad: far beyond the resync tolerance
        held['q'] = moved
        assert probe.spin_until(lambda: len(commands) > 5, 10.0), 'the cycle slept on'
        probe.node.destroy_timer(timer)
        teleop.destroy_node()
    first = joint_state_to_arrays(commands[0], MODEL.joint_names).position
    assert np.max(np.abs(first - moved)) < 0.01, 'the motion did not start from the new pose'
