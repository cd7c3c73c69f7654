"""
Teleoperation core without rclpy.

Teleoperation core without rclpy: commanded tip speed, limits never exceeded, blocking at an
obstacle (checked with an independent capsule-sphere distance), at the workspace boundary, smooth
timeout stop, targets (also from q = 0 and streamed), off-family start poses, truthful status,
master mode (clutch, scaling, tremor filter).
"""
import numpy as np
import pytest
from snake_description import default_model
from snake_description.kinematics import joint_positions, tip_position
from snake_kinematics.geometric import solve
from snake_msgs_bridge.errors import MessageError
from snake_msgs_bridge.geometry import twist_to_arrays
from snake_planner.obstacles import Obstacle
from snake_planner.teleop import (CLEARANCE, CLUTCH, IDLE, OK, PLANNING, SINGULAR, STALLED,
                                  TeleopConfig, TeleopCore, TIMEOUT, tip_positions, UNREACHABLE,
                                  WORKSPACE)

MODEL = default_model()
DT_NS = 10_000_000
START_TIP = np.array([0.25, 0.03, 0.16])
Q0 = solve(MODEL, START_TIP, seed=np.zeros(6), insertion=0.0).q


def core_at(q=Q0, obstacles=(), **config):
    core = TeleopCore(MODEL, TeleopConfig.for_model(MODEL, **config))
    core.set_joint_state(q)
    if obstacles:
        core.set_obstacles(obstacles)
    return core


def step1(core, t):
    """Return the cycle due at t (the core's grid is t0 + k DT_NS here), or None."""
    steps = core.step(t)
    assert len(steps) <= 1
    return steps[0] if steps else None


def run(core, velocity, cycles, t0=0, command=True):
    """Step `cycles` times at 100 Hz, commanding `velocity` every cycle if `command`."""
    out, t = [], t0
    for _ in range(cycles):
        t += DT_NS
        if command:
            core.command_velocity(velocity, t)
        out.append(step1(core, t))
    return out, t


def check_limits(qs, dt=DT_NS * 1e-9):
    """Independent check of velocity/acceleration limits on successive setpoints."""
    qd = np.diff(qs, axis=0) / dt
    assert np.all(np.abs(qd) <= MODEL.velocity_limit * (1 + 1e-9) + 1e-12)
    qdd = np.diff(qd, axis=0) / dt
    assert np.all(np.abs(qdd) <= MODEL.acceleration_limit * (1 + 1e-6) + 1e-9)
    assert np.all(qs >= MODEL.lower - 1e-12) and np.all(qs <= MODEL.upper + 1e-12)


def sphere_clearance(q, center, radius):
    """Min distance of the link capsules to a sphere: point-segment distances, by hand."""
    pts = joint_positions(MODEL, q)
    best = np.inf
    for a, b in zip(pts[:-1], pts[1:]):
        ab = b - a
        t = np.clip(np.dot(center - a, ab) / np.dot(ab, ab), 0.0, 1.0)
        best = min(best, np.linalg.norm(center - (a + t * ab)))
    return best - radius - MODEL.link_radius


def test_constant_velocity_moves_the_tip_at_the_commanded_speed():
    core = core_at()
    steps, _ = run(core, [0.01, 0.0, 0.0], 100)
    qs = np.array([Q0] + [s.q for s in steps])
    check_limits(qs)
    tips = tip_position(MODEL, qs)
    v = np.diff(tips[20:], axis=0) / (DT_NS * 1e-9)
    np.testing.assert_allclose(v, np.tile([0.01, 0.0, 0.0], (len(v), 1)), atol=1e-9)
    assert steps[0].reason == PLANNING              # the first setpoint is at rest, commanded
    assert all(s.reason == OK for s in steps[1:])


def test_speed_is_capped_and_angular_free():
    core = core_at(max_tip_speed=0.005)
    steps, _ = run(core, [0.0, 0.0, -0.05], 60)
    tips = tip_position(MODEL, np.array([s.q for s in steps]))
    want = np.tile([0, 0, -0.005], (19, 1))
    np.testing.assert_allclose(np.diff(tips[-20:], axis=0) / 0.01, want,
                               atol=1e-9, rtol=1e-5)   # the cap keeps 2e-6 relative distance


def test_obstacle_stops_the_tip_at_the_margin_and_motion_away_is_free():
    center, radius = START_TIP + [0.015, 0.0, 0.0], 0.004
    pose = np.eye(4)
    pose[:3, 3] = center
    core = core_at(obstacles=[Obstacle(1, 'sphere', pose, dims=[radius])])
    steps, t = run(core, [0.02, 0.0, 0.0], 150)
    qs = np.array([Q0] + [s.q for s in steps])
    check_limits(qs)
    clear = np.array([sphere_clearance(q, center, radius) for q in qs])
    assert clear.min() >= MODEL.clearance_margin - 1e-6
    assert clear[-1] <= MODEL.clearance_margin + 1e-3      # it did get to the margin
    assert CLEARANCE in {s.reason for s in steps}
    x_blocked = tip_position(MODEL, qs[-1])[0]
    # moving away (-x) is allowed at once
    away, _ = run(core, [-0.02, 0.0, 0.0], 40, t0=t)
    assert tip_position(MODEL, away[-1].q)[0] < x_blocked - 0.005
    assert away[-1].reason == OK


def test_workspace_boundary_blocks_without_jumps():
    core = core_at()
    steps, _ = run(core, [0.02, 0.0, 0.0], 700)
    qs = np.array([Q0] + [s.q for s in steps])
    check_limits(qs)
    assert steps[-1].reason in (WORKSPACE, 'joint_limits', SINGULAR)   # the stretched boundary
    tips = tip_position(MODEL, qs)
    # stopped along x: the last cycles barely move in x
    assert abs(tips[-1, 0] - tips[-10, 0]) < 1e-4
    # never beyond the reach of the four bend links from P_R2 (origin of frame 2)
    reach = np.linalg.norm(tips - joint_positions(MODEL, qs)[:, 2], axis=1)
    assert reach.max() <= 4 * MODEL.dh_a[2] + 1e-9


def test_timeout_stops_smoothly_then_idles():
    core = core_at()
    moving, t = run(core, [0.0, 0.01, 0.0], 30)
    after, _ = run(core, None, 40, t0=t, command=False)
    assert after[0] is not None and TIMEOUT in {s.reason for s in after if s is not None}
    done = [s for s in after if s is not None]
    qs = np.array([moving[-1].q] + [s.q for s in done])
    check_limits(np.array([s.q for s in moving] + [s.q for s in done]))
    speeds = [np.linalg.norm(s.tip_velocity) for s in done]
    assert speeds[-1] == 0.0 and all(b <= a + 1e-12 for a, b in zip(speeds, speeds[1:]))
    assert after[-1] is None and core.reason == IDLE and core.idle
    # the stop took more than one cycle (smooth, within the tip acceleration limit)
    moved = np.linalg.norm(tip_position(MODEL, qs[-1]) - tip_position(MODEL, qs[0]))
    assert len(done) >= 2 and moved > 0


def test_target_is_reached():
    core = core_at()
    goal = START_TIP + [-0.004, 0.003, 0.002]
    core.command_target(goal, 0)
    t, last = 0, None
    for _ in range(300):
        t += DT_NS
        s = step1(core, t)
        last = s or last
        if s is None:
            break
    assert core.idle
    np.testing.assert_allclose(tip_position(MODEL, last.q), goal, atol=2e-5)


def test_off_family_start_moves_on_the_line_within_limits():
    q_off = Q0 + np.array([0.0, 0.0, 0.05, -0.1, 0.05, 0.08])
    core = core_at(q_off)
    steps, _ = run(core, [0.0, 0.0, 0.01], 80)
    qs = np.array([q_off] + [s.q for s in steps if s is not None])
    check_limits(qs)
    tips = tip_position(MODEL, qs)
    along_z = np.tile(tips[0, :2], (len(tips), 1))
    np.testing.assert_allclose(tips[:, :2], along_z, atol=1e-9)
    assert tips[-1, 2] - tips[0, 2] > 0.005


def test_idle_setpoint_follows_the_measured_joints_when_the_robot_was_moved():
    core = core_at()
    assert step1(core, DT_NS) is None
    settling = Q0 + [0.0, 1e-4, -1e-4, 0.0, 0.0, 0.0]      # still settling onto the setpoint: kept
    core.set_joint_state(settling)
    np.testing.assert_array_equal(core.q, Q0)
    moved = Q0 + [0.0, 0.05, 0.05, -0.05, 0.0, 0.05]        # moved by someone else: adopted
    core.set_joint_state(moved)
    np.testing.assert_array_equal(core.q, moved)


def test_a_motion_after_the_robot_settled_late_starts_where_the_robot_rests():
    """
    The robot plays the stream back 0.1 s late; the next motion starts from its rest pose.

    Idle, the core took a state of the robot still catching up (more than the resync
    tolerance away) and then no more once the gap was small: the setpoint stayed between
    the robot's lagged pose and its rest, and the next motion's first step jumped the
    robot's tip by 0.9 mm in 10 ms (0.09 m/s against the 0.02 m/s cap; found by driving the
    stack). Checked on the robot's side: the tip of its rest pose to the first setpoint.
    """
    core = core_at(np.array([0.0, 0.0, 0.5, -0.2, -0.5, -0.4]))
    t, steps = 10 ** 9, []
    for k in range(160):
        if k < 100:
            core.command_velocity(np.array([-0.02, 0.0, 0.0]), t)
        steps += core.step(t)
        t += DT_NS
    assert core.idle
    for s in steps[-14:] + steps[-1:] * 3:    # catching up 0.1 s late, then at rest (100 Hz)
        core.set_joint_state(s.q)
    rest = steps[-1].q
    core.command_velocity(np.array([0.02, 0.0, 0.0]), t)
    moved = [s.q for s in core.step(t) + core.step(t + DT_NS) + core.step(t + 2 * DT_NS)]
    tips = tip_position(MODEL, np.array([rest] + moved))
    speeds = np.linalg.norm(np.diff(tips, axis=0), axis=1) / (DT_NS * 1e-9)
    assert np.all(speeds <= 0.02 * (1 + 1e-9)), speeds
    check_limits(np.array([rest, rest] + moved))


def test_a_robot_behind_on_the_setpoints_path_is_not_adopted_one_moved_off_it_is():
    core = core_at()
    steps, t = run(core, [0.01, 0.0, 0.0], 60)
    _, t = run(core, np.zeros(3), 40, t0=t, command=False)
    assert core.idle
    last = core.q.copy()
    sent = np.array([s.q for s in steps if s is not None])
    behind = 0.5 * (sent[20] + sent[21])            # on the path, far from its end
    assert np.any(np.abs(behind - last) > MODEL.velocity_limit * 5e-3)
    core.set_joint_state(behind)
    np.testing.assert_array_equal(core.q, last)      # still on its way: kept
    off = behind + [0.0, 0.0, 0.05, 0.0, 0.0, 0.0]   # off the path: moved by someone else
    core.set_joint_state(off)
    np.testing.assert_array_equal(core.q, off)
    core.set_joint_state(off + 1e-6)                 # noise within the tolerance: kept
    np.testing.assert_array_equal(core.q, off)


def test_once_settled_a_move_back_along_the_old_path_is_adopted():
    """The path is forgotten once the robot reached the setpoint: later moves are others'."""
    core = core_at()
    steps, t = run(core, [0.01, 0.0, 0.0], 60)
    _, t = run(core, np.zeros(3), 40, t0=t, command=False)
    core.set_joint_state(core.q.copy())              # settled
    back = np.array([s.q for s in steps if s is not None])[10]
    core.set_joint_state(back)
    np.testing.assert_array_equal(core.q, back)


@pytest.mark.parametrize('vx', [-1e160, -np.inf], ids=['too_large_to_square', 'infinite'])
def test_a_huge_velocity_is_capped_not_dropped(vx):
    """
    A linear.x of -1e160 m/s moves the tip at the cap along -x.

    Too large to square (teleop_node takes only finite input, but its speed_scale can make
    an infinite part of 1e308).
    """
    core = core_at()
    steps, _ = run(core, [vx, 0.0, 0.0], 100)
    qs = np.array([Q0] + [s.q for s in steps if s is not None])
    check_limits(qs)
    tips = tip_position(MODEL, qs)
    speeds = np.linalg.norm(np.diff(tips, axis=0), axis=1) / (DT_NS * 1e-9)
    cap = TeleopConfig.for_model(MODEL).max_tip_speed
    assert np.all(speeds <= cap * (1 + 1e-9)) and speeds[-1] == pytest.approx(cap, rel=1e-5)
    assert tips[-1][0] < tips[0][0] - 0.01
    np.testing.assert_allclose(tips[-1][1:], tips[0][1:], atol=1e-9)


def test_a_motion_starts_from_rest_then_accelerates():
    core = core_at()
    assert step1(core, DT_NS) is None                          # idle
    core.command_velocity([0.01, 0.0, 0.0], 2 * DT_NS)
    first = step1(core, 2 * DT_NS)
    np.testing.assert_array_equal(first.q, Q0)
    assert not np.any(first.qd)
    second = step1(core, 3 * DT_NS)
    assert np.all(np.abs(second.qd) <= MODEL.acceleration_limit * DT_NS * 1e-9 + 1e-12)
    assert np.any(second.qd)


def test_twist_conversion_rejects_non_finite():
    from geometry_msgs.msg import Twist, Vector3
    lin, ang = twist_to_arrays(Twist(linear=Vector3(x=1.0, y=2.0, z=3.0), angular=Vector3(z=0.5)))
    np.testing.assert_array_equal(lin, [1, 2, 3])
    np.testing.assert_array_equal(ang, [0, 0, 0.5])
    with pytest.raises(MessageError) as e:
        twist_to_arrays(Twist(linear=Vector3(x=float('nan'))))
    assert e.value.reason == 'non_finite'


def test_unreachable_target_stops_at_the_nearest_reachable_point_with_the_reason():
    core = core_at()
    core.command_target([0.6, 0.0, 0.1], 0)       # beyond the reach of the bend links
    t, reasons, last = 0, [], None
    for _ in range(3000):
        t += DT_NS
        s = step1(core, t)
        if s is None:
            break
        reasons.append(s.reason)
        last = s
    assert core.idle and UNREACHABLE in reasons and OK not in reasons[1:]
    tip = tip_position(MODEL, last.q)
    reach = np.linalg.norm(tip - joint_positions(MODEL, last.q)[2])
    assert reach == pytest.approx(4 * MODEL.dh_a[2], abs=1e-6)      # on the workspace boundary


def test_closed_form_tip_is_the_dh_chain():
    Q = np.random.default_rng(5).uniform(MODEL.lower, MODEL.upper, size=(200, 6))
    np.testing.assert_allclose(tip_positions(MODEL, Q), tip_position(MODEL, Q), atol=1e-14, rtol=0)


def drive(core, cycles, each=None):
    out, t = [], 0
    for k in range(cycles):
        t += DT_NS
        if each is not None:
            each(core, t, k)
        s = step1(core, t)
        if s is not None:
            out.append(s)
        elif core.idle and k > 2:
            break
    return out


def test_plus_x_from_the_stretched_pose_never_moves_and_says_why():
    core = core_at(np.zeros(6))
    steps = drive(core, 100, lambda c, t, k: c.command_velocity([0.02, 0.0, 0.0], t))
    tips = tip_position(MODEL, np.array([s.q for s in steps]))
    np.testing.assert_allclose(tips, np.tile([0.32, 0.0, 0.1], (len(tips), 1)), atol=1e-12)
    assert {s.reason for s in steps[1:]} == {WORKSPACE}


def test_circle_centre_from_q0_on_the_straight_line_under_the_cap_in_time():
    goal = np.array([0.19, 0.02, 0.13])
    core = core_at(np.zeros(6))
    core.command_target(goal, DT_NS // 2)
    steps = drive(core, 2000)
    qs = np.array([np.zeros(6)] + [s.q for s in steps])
    check_limits(qs)
    tips = tip_position(MODEL, qs)
    speed = np.linalg.norm(np.diff(tips, axis=0), axis=1) / 0.01
    assert speed.max() <= 0.02 * 1.01
    u = (goal - tips[0]) / np.linalg.norm(goal - tips[0])
    d = tips - tips[0]
    assert np.linalg.norm(d - np.outer(d @ u, u), axis=1).max() < 5e-4
    assert np.linalg.norm(tips[-1] - goal) < 1e-3
    assert len(steps) * 0.01 < np.linalg.norm(goal - tips[0]) / 0.02 + 2.0


def test_streamed_goal_updates_do_not_restart_the_ramp():
    core = core_at()
    goal = START_TIP + [0.0, 0.0, 0.02]

    def each(c, t, k):
        for j in range(10):                       # 1 kHz re-sends of a goal moving at 5 mm/s
            c.command_target(goal + [0.0, 0.0, 0.005 * (t * 1e-9 + j * 1e-3)], t + j * 1_000_000)
    steps = drive(core, 150, each)
    v = np.array([np.linalg.norm(s.tip_velocity) for s in steps])
    assert v[10:100].min() > 0.019                # at full speed all along, no restart from rest
    check_limits(np.array([s.q for s in steps]))


def test_no_progress_is_never_reported_as_ok():
    # a goal reached by a detour only: the status never claims 'ok' while the tip stalls
    core = core_at(np.zeros(6))
    steps = drive(core, 60, lambda c, t, k: c.command_velocity([-0.02, 0.0, 0.0], t))
    tips = tip_position(MODEL, np.array([s.q for s in steps]))
    for k in range(20, len(steps)):
        progress = tips[k, 0] - tips[k - 20, 0]
        if progress > -0.1 * 0.02 * 0.2:          # < a tenth of 0.2 s of commanded progress
            assert steps[k].reason in (SINGULAR, STALLED, WORKSPACE), (k, steps[k].reason)


def test_master_clutch_scaling_and_no_jump_on_engage():
    core = core_at(motion_scale=0.2, tremor_cutoff_hz=4.0)
    tip0 = tip_position(MODEL, Q0)
    master = np.array([0.5, -0.2, 0.1])
    t = 0
    out = []

    def feed(m, cycles):
        nonlocal t
        for _ in range(cycles):
            for j in range(5):
                core.command_master(m, t + j * 2_000_000)
            t += DT_NS
            out.extend(core.step(t))
    core.set_clutch(True, 0)
    feed(master, 20)                               # engaged at rest: offset taken, no motion
    assert np.allclose(tip_position(MODEL, core.q), tip0, atol=1e-12)
    feed(master + [0.03, 0.0, 0.0], 200)           # 30 mm of master -> 6 mm of tip
    moved = tip_position(MODEL, core.q) - tip0
    np.testing.assert_allclose(moved, [0.006, 0.0, 0.0], atol=0.006 * 0.01)
    core.set_clutch(False, t)
    feed(master + [0.5, 0.5, 0.5], 50)             # released: the master moves, the tip holds
    held = tip_position(MODEL, core.q)
    assert core.reason in (CLUTCH, IDLE)
    core.set_clutch(True, t)
    feed(master + [0.5, 0.5, 0.5], 30)             # engaged again: no jump
    np.testing.assert_allclose(tip_position(MODEL, core.q), held, atol=1e-9)
    check_limits(np.array([s.q for s in out]))


def test_a_target_before_any_joint_state_is_kept_and_approached_once_one_arrives():
    core = TeleopCore(MODEL, TeleopConfig.for_model(MODEL))
    goal = START_TIP + [0.0, 0.0, 0.003]
    core.command_target(goal, 0)
    assert core.step(DT_NS) == []                 # no pose yet: nothing is sent
    core.set_joint_state(Q0)
    steps = drive(core, 200)
    assert core.idle and np.linalg.norm(tip_position(MODEL, steps[-1].q) - goal) < 1e-5


def centre_with_the_scene_at(arrival):
    """
    Drive from q = 0 to the circle's centre, the default scene set at cycle `arrival`.

    Asserts that the centre was reached (FK, 2e-5 m) and nothing given up; returns (scene,
    centre, setpoints (K, 6) from q = 0, reasons, index of the first setpoint after the set).
    """
    from snake_planner.obstacles import load_scene, scene_path

    scene = list(load_scene(scene_path('default')))
    centre = np.array([0.19, 0.02, 0.13])
    core = core_at(np.zeros(6))
    core.command_target(centre, 0)
    qs, reasons, t = [np.zeros(6)], [], 0
    for k in range(3000):
        t += DT_NS
        if k == arrival:
            core.set_obstacles(scene)
            arrived = len(qs)
        s = step1(core, t)
        if s is not None:
            qs.append(s.q)
            reasons.append(s.reason)
        if core.idle and k > arrival + 5:
            break
    qs = np.array(qs)
    assert core.idle and core.gave_up is None, reasons[-5:]
    np.testing.assert_allclose(tip_position(MODEL, qs[-1]), centre, atol=2e-5)
    return scene, centre, qs, reasons, arrived


def test_a_target_whose_obstacles_arrive_mid_motion_is_reached_by_the_planned_path():
    """
    From q = 0 to the circle's centre, the default scene set 0.2 s after the target.

    The line (made without obstacles) is blocked, its one re-plan at rest fails, and the
    straight joint line to a clear IK member would cross an obstacle: the core follows the
    planner's waypoints instead (before: given up 'stalled', 133 mm short). Checked apart from
    the core: limits by finite differences, clearance by coal (planner_checks) from the set's
    arrival on, the tip by the description's FK.
    """
    from planner_checks import min_clearance

    scene, centre, qs, reasons, arrived = centre_with_the_scene_at(20)
    assert 'joint_space' in reasons
    check_limits(qs)
    assert min_clearance(MODEL, qs[arrived:], scene)[0].min() >= MODEL.clearance_margin - 1e-9


@pytest.mark.parametrize('arrival', [50, 100, 150])
def test_a_target_whose_obstacles_arrive_onto_the_links_escapes_then_is_reached(arrival):
    """
    From q = 0 to the circle's centre, the default scene set 0.5-1.5 s after the target.

    The links are 5-13 mm inside an obstacle when the set comes (the line was made without
    it). The core escapes (teleop_escape: never deeper than the links were) and then reaches
    the goal as from any rest (before: given up 'stalled' or 'clearance', 95-120 mm short).
    Checked apart from the core, from the first joint-space setpoint after the set's arrival
    on: limits by finite differences, clearance by coal (planner_checks) never below the
    lowest before it less FLOOR_DIP, and once back out of the margin never inside it again.
    """
    from planner_checks import min_clearance
    from snake_planner.teleop_escape import FLOOR_DIP

    scene, centre, qs, reasons, arrived = centre_with_the_scene_at(arrival)
    check_limits(qs)
    c = min_clearance(MODEL, qs, scene)[0]
    margin = MODEL.clearance_margin
    assert c[arrived] < margin - 5e-3           # the set came onto the links
    first = arrived + reasons[arrived - 1:].index('joint_space')
    # never below where the links were found (fixed: a ratchet of FLOOR_DIP per setpoint
    # would fail this), the braking sequence made before the set's arrival included
    assert c[first:].min() >= c[arrived:first + 1].min() - FLOOR_DIP - 1e-7
    out = first + int(np.argmax(c[first:] >= margin))
    assert c[out] >= margin and c[out:].min() >= margin - 1e-7


def test_a_velocity_command_inside_the_margin_only_moves_the_links_away():
    """
    A sphere set onto a link at rest: cmd_vel either way along x, y, z never takes it deeper.

    Each direction for 0.3 s from the same pose: the clearance (coal, planner_checks) of
    every setpoint to that sphere stays at or above the start's less FLOOR_DIP, a second
    sphere just beside the tip keeps the whole margin, and some direction moves the tip
    (by more than 1 mm) and raises the clearance.
    """
    from planner_checks import min_clearance
    from snake_planner.teleop_escape import FLOOR_DIP

    pts = joint_positions(MODEL, Q0)
    centre = 0.5 * (pts[3] + pts[4])
    pose = np.eye(4)
    pose[:3, 3] = centre + [0.0, 0.0, 0.004]
    sphere = [Obstacle(1, 'sphere', pose, dims=[0.004])]
    c0 = min_clearance(MODEL, Q0[None], sphere)[0][0]
    assert c0 < 0.0                              # inside the sphere
    # and one the links are clear of, 1 mm beyond the margin beside the tip (-y, a way out
    # of the first): it keeps the whole margin (the floor is the first sphere's only)
    near = np.eye(4)
    near[:3, 3] = START_TIP - [0.0, MODEL.link_radius + MODEL.clearance_margin + 0.004, 0.0]
    beside = [Obstacle(2, 'sphere', near, dims=[0.003])]
    assert min_clearance(MODEL, Q0[None], beside)[0][0] >= MODEL.clearance_margin
    moved = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            core = core_at(Q0, sphere + beside)
            steps, _ = run(core, sign * 0.01 * np.eye(3)[axis], 30)
            qs = np.array([Q0] + [s.q for s in steps if s is not None])
            c = min_clearance(MODEL, qs, sphere)[0]
            assert c.min() >= c0 - FLOOR_DIP - 1e-7, (axis, sign, c.min(), c0)
            assert min_clearance(MODEL, qs, beside)[0].min() >= MODEL.clearance_margin - 1e-9
            check_limits(qs)
            travel = np.linalg.norm(tip_position(MODEL, qs[-1]) - START_TIP)
            moved.append(travel > 1e-3 and c[-1] > c0 + 1e-3)
    assert any(moved), moved


def test_a_floor_of_the_old_pose_is_dropped_when_the_robot_is_moved_while_idle():
    """
    Found 5 mm inside a sphere, then moved by someone else to 1 mm inside its margin.

    A floor is kept while the links are inside (cmd_vel -x, then the timeout); the robot is
    then moved (a joint state 0.8 mm from the sphere, inside the 2 mm margin) and commanded
    back towards it: its setpoints go no deeper than that pose (coal, planner_checks), not
    down to the old pose's floor.
    """
    from planner_checks import min_clearance
    from snake_planner.teleop_escape import FLOOR_DIP

    pts = joint_positions(MODEL, Q0)
    pose = np.eye(4)
    pose[:3, 3] = 0.5 * (pts[3] + pts[4]) + [0.0, 0.0, 0.004]
    sphere = [Obstacle(1, 'sphere', pose, dims=[0.004])]
    core = core_at(Q0, sphere)
    _, t = run(core, np.array([-0.01, 0.0, 0.0]), 10)
    _, t = run(core, np.zeros(3), 40, t0=t, command=False)
    assert core.idle
    q1 = solve(MODEL, START_TIP + [-0.01, -0.01, 0.0], seed=Q0).q
    c1 = min_clearance(MODEL, q1[None], sphere)[0][0]
    assert 0.0 < c1 < MODEL.clearance_margin - 1e-3
    core.set_joint_state(q1)
    back = np.array([0.01, 0.01, 0.0]) / np.sqrt(2.0) * 0.01
    steps, _ = run(core, back, 100, t0=t)
    # the floor the checks kept is the new pose's (the old one was 5 mm below it)
    assert core.checker.margin >= c1 - FLOOR_DIP - 1e-7, core.checker.margin
    qs = np.array([q1] + [s.q for s in steps if s is not None])
    assert min_clearance(MODEL, qs, sphere)[0].min() >= c1 - FLOOR_DIP - 1e-7


@pytest.mark.parametrize('compiled', [True, False])
def test_a_new_direction_at_rest_after_a_blocked_one_moves_where_addresses_repeat(
        monkeypatch, compiled):
    """
    Blocked at rest (+x from q = 0), then -x: the tip moves back, whatever the lines' ids.

    The core remembers a blocked state at rest so as not to search it again; it named the
    line by id(), and a new line at a freed line's address took the old answer: the tip held,
    'workspace_boundary', for as long as -x was commanded. Every id() made the same here.
    """
    import snake_planner.teleop as teleop
    monkeypatch.setattr(teleop, 'id', lambda obj: 0, raising=False)
    core = TeleopCore(MODEL, TeleopConfig.for_model(MODEL), compiled=compiled)
    core.set_joint_state(np.zeros(6))
    blocked, t = run(core, np.array([0.01, 0.0, 0.0]), 30)
    assert [s.reason for s in blocked[-5:]] == [WORKSPACE] * 5
    assert np.array_equal(core.q, np.zeros(6))
    back, _ = run(core, np.array([-0.01, 0.0, 0.0]), 30, t0=t)
    tips = tip_positions(MODEL, np.array([s.q for s in back]))
    assert tips[-1][0] < tip_positions(MODEL, np.zeros((1, 6)))[0][0] - 1e-3, tips[-1]
    assert back[-1].reason == OK


def check_limits_on_stamps(steps):
    """Check the velocity and acceleration limits by finite differences over the stamps."""
    qs = np.array([s.q for s in steps])
    t = np.array([s.t_ns for s in steps]) * 1e-9
    assert np.all(np.diff(t) > 0.0)
    qd = np.diff(qs, axis=0) / np.diff(t)[:, None]
    assert np.all(np.abs(qd) <= MODEL.velocity_limit * (1 + 1e-9) + 1e-12)
    qdd = np.diff(qd, axis=0) / np.diff(t)[1:, None]
    assert np.all(np.abs(qdd) <= MODEL.acceleration_limit * (1 + 1e-6) + 1e-9), qdd[:3]


@pytest.mark.parametrize('late_cycles', [3, 5, 40])
def test_a_late_first_cycle_after_the_start_setpoint_keeps_the_limits_on_the_stamps(late_cycles):
    """
    The cycle after a motion's first (at rest) setpoint comes late: the stream stays in limits.

    The grid restarts at the late tick, since at rest a gap in the stamps moves nothing; its
    first step from rest must then not follow the start setpoint's older stamp directly (the
    robot, playing the stream by its stamps, would accelerate 1.5-1.7x over the limit: seen
    at the acceleration check of test_parameters_live on a loaded machine). Checked on the
    stamps the setpoints carry.
    """
    core = core_at(np.array([0.001, 0.3, 0.5, -0.4, 0.3, 0.2]))
    t = 10 ** 9
    core.command_velocity(np.array([0.01, 0.0, 0.0]), t)
    steps = core.step(t)
    assert len(steps) == 1 and steps[0].reason == PLANNING
    t += late_cycles * DT_NS
    for _ in range(60):
        core.command_velocity(np.array([0.01, 0.0, 0.0]), t)
        steps += core.step(t)
        t += DT_NS
    assert len(steps) > 55
    check_limits_on_stamps(steps)
    # the repeated rest setpoint says what the start setpoint said (never 'idle': commanded)
    assert [s.reason for s in steps[:2]] == [PLANNING, PLANNING]
    assert IDLE not in {s.reason for s in steps}
