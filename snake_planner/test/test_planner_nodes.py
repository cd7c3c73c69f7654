"""
obstacle_node and planner_node in one process.

Private context, the nodes plus a probe on one executor. Safety is checked with planner_checks
(coal pair loop on the description FK).
"""
import gc
import math
import threading

from geometry_msgs.msg import Point, Pose, PoseArray
import numpy as np
from planner_checks import min_clearance
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from snake_description import default_model, frame_poses
from snake_description.paths import paper_circle
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import ERROR, OK, status_level, status_values, WARN
from snake_msgs_bridge.joint_state import arrays_to_joint_state, joint_state_to_arrays
from snake_msgs_bridge.markers import marker_array_to_specs
from snake_msgs_bridge.stamps import ns_to_time, time_to_ns
from snake_msgs_bridge.testing.probe import Probe
from snake_msgs_bridge.testing.stamp_seconds import seconds, stamp_seconds
from snake_msgs_bridge.trajectory import joint_trajectory_to_arrays
from snake_planner.obstacle_markers import obstacles_from_specs
from snake_planner.obstacle_node import ObstacleNode
from snake_planner.obstacles import scene_path
from snake_planner.planner_node import HALT_WAIT_S, PlannerNode
from snake_planner.stream import SetpointStream
from visualization_msgs.msg import Marker, MarkerArray
import yaml

MODEL = default_model()
NAMES = MODEL.joint_names


@pytest.fixture
def probe():
    p = Probe('planner_probe')
    nodes = []

    def add(node_class, **params):
        node = node_class(context=p.context,
                          parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        p.add_node(node)
        nodes.append(node)
        return node

    p.start = add
    p.closers = []
    yield p
    for close in p.closers:
        close()
    for node in nodes:
        node.destroy_node()
    p.close()


def _marker(mtype, ns, mid, scale, xyz, frame='base_link', action=Marker.ADD):
    m = Marker(type=mtype, ns=ns, id=mid, action=action)
    m.header.frame_id = frame
    m.header.stamp = ns_to_time(1_000 + mid)
    m.pose.position.x, m.pose.position.y, m.pose.position.z = xyz
    m.pose.orientation.w = 1.0
    m.scale.x, m.scale.y, m.scale.z = scale
    return m


def _current_set(arrays):
    specs, rejected = marker_array_to_specs(arrays[-1], 'base_link')
    assert not rejected
    return {o.key: o for o in obstacles_from_specs(specs)}


def test_late_joiner_gets_the_scene_with_rviz_scales(probe):
    probe.start(ObstacleNode)
    probe.spin_for(0.3)
    sets = probe.subscribe(topics.OBSTACLES)
    assert probe.spin_until(lambda: sets, 5.0)
    assert sets[0].markers[0].action == Marker.DELETEALL
    with open(scene_path('default'), encoding='utf-8') as f:
        scene = {d['id']: d for d in yaml.safe_load(f)['obstacles']}
    by_id = {m.id: m for m in sets[0].markers[1:]}
    assert set(by_id) == set(scene)
    for oid, d in scene.items():
        m = by_id[oid]
        scale = [m.scale.x, m.scale.y, m.scale.z]
        if d['type'] == 'sphere':
            assert m.type == Marker.SPHERE and scale == [2 * d['radius']] * 3
        elif d['type'] == 'box':
            assert m.type == Marker.CUBE and scale == d['size']
        elif d['type'] == 'cylinder':
            assert m.type == Marker.CYLINDER and scale == [
                2 * d['radius'], 2 * d['radius'], d['length']]
        else:
            assert m.type == Marker.TRIANGLE_LIST and len(m.points) == 3 * len(d['faces'])
        assert [m.pose.position.x, m.pose.position.y,
                m.pose.position.z] == d['xyz'] and m.text == d['name']


def test_updates_add_modify_delete_and_bad_markers_are_rejected(probe):
    probe.start(ObstacleNode)
    sets, statuses = probe.subscribe(topics.OBSTACLES), probe.subscribe(topics.OBSTACLES_STATUS)
    assert probe.spin_until(lambda: sets, 5.0)
    assert probe.wait_for_subscribers(topics.OBSTACLES_UPDATE)
    add = _marker(Marker.SPHERE, 'extra', 1, (0.01, 0.01, 0.01), (0.3, 0.1, 0.2))
    modify = _marker(Marker.CUBE, 'scene', 2, (0.01, 0.02, 0.03), (0.05, 0.05, 0.25))
    delete = _marker(0, 'scene', 5, (0, 0, 0), (0, 0, 0), action=Marker.DELETE)
    bad = [_marker(Marker.ARROW, 'bad', 1, (0.1, 0.1, 0.1), (0, 0, 0)),
           _marker(Marker.SPHERE, 'bad', 2, (0.0, 0.0, 0.0), (0, 0, 0)),
           _marker(Marker.CUBE, 'bad', 3, (0.01, float('nan'), 0.01), (0, 0, 0)),
           _marker(Marker.CUBE, 'bad', 4, (0.01, 0.01, 0.01), (0, 0, 0), frame='world'),
           _marker(0, 'bad', 5, (0, 0, 0), (0, 0, 0), action=Marker.DELETE)]
    probe.publish(topics.OBSTACLES_UPDATE, MarkerArray(markers=[add, bad[0], modify, bad[1],
                                                                delete, bad[2], bad[3],
                                                                bad[4]]))
    assert probe.spin_until(lambda: statuses and len(sets) >= 2, 5.0)
    status = statuses[0]
    values = status_values(status)
    assert status_level(status) == ERROR and values['reason'] == 'unknown_type'
    assert values['rejected'] == ('bad/1:unknown_type,bad/2:bad_size,bad/3:bad_size,'
                                  'bad/4:wrong_frame,bad/5:unknown_marker')
    assert values['applied'] == '3' and time_to_ns(status.header.stamp) == add.header.stamp.nanosec
    current = _current_set(sets)
    assert ('extra', 1) in current and current[('extra', 1)].dims[0] == pytest.approx(0.005)
    assert current[('scene', 2)].kind == 'box' and list(
        current[('scene', 2)].dims) == [0.01, 0.02, 0.03]
    assert ('scene', 5) not in current and len(current) == 5
    clear = _marker(0, '', 0, (0, 0, 0), (0, 0, 0), action=Marker.DELETEALL)
    probe.publish(topics.OBSTACLES_UPDATE, MarkerArray(markers=[clear]))
    assert probe.spin_until(lambda: len(statuses) >= 2 and len(sets) >= 3, 5.0)
    assert status_level(statuses[1]) == OK and _current_set(sets) == {}


def _request(points, stamp_ns, frame='base_link'):
    msg = PoseArray()
    msg.header.frame_id = frame
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.poses = [Pose(position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))) for p in points]
    return msg


class FakeRobot:
    """
    The robot, in the probe's process but on its own node, executor and thread.

    /joint_states every `period` s at `q`, which follows every /snake/joint_command at once (a test
    may also put it anywhere); `alive = False` stops the states (a dead robot_node). `last_ns`: the
    stamp (probe clock) of the last state sent. Its own thread, as robot_node is its own process:
    the states keep coming while the test's thread computes between spins (converting a long
    trajectory took up to 1.2 s on a loaded machine, more than joint_state_timeout).
    """

    def __init__(self, probe, q0, period=0.02):
        self.q, self.alive, self.last_ns = np.array(q0, dtype=float), True, None
        self.node = Node('fake_robot', context=probe.context)
        self.node.create_subscription(topics.JOINT_COMMAND.msg_class, topics.JOINT_COMMAND.name,
                                      self._follow, topics.JOINT_COMMAND.qos)
        self._pub = self.node.create_publisher(topics.JOINT_STATES.msg_class,
                                               topics.JOINT_STATES.name, topics.JOINT_STATES.qos)
        self.node.create_timer(period, self._publish)
        self._executor = SingleThreadedExecutor(context=probe.context)
        self._executor.add_node(self.node)
        self._running = True
        self._thread = threading.Thread(target=self._spin, name='fake_robot', daemon=True)
        self._thread.start()
        probe.closers.append(self.close)

    def _spin(self) -> None:
        while self._running:
            self._executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self._running = False
        self._thread.join()
        self._executor.shutdown()
        self.node.destroy_node()

    def _follow(self, msg) -> None:
        self.q = joint_state_to_arrays(msg, NAMES).position

    def _publish(self) -> None:
        if self.alive:
            self.last_ns = self.node.get_clock().now().nanoseconds
            self._pub.publish(arrays_to_joint_state(NAMES, self.q, stamp_ns=self.last_ns))


def _start_planner(probe, q0=np.zeros(6), **params):
    probe.start(ObstacleNode)
    probe.start(PlannerNode, **params)
    status, traj = probe.subscribe(topics.PLAN_STATUS), probe.subscribe(topics.PLAN_TRAJECTORY)
    cmds = probe.subscribe(topics.JOINT_COMMAND)
    assert probe.wait_for_subscribers(
        topics.JOINT_STATES) and probe.wait_for_subscribers(
        topics.PLAN_REQUEST)
    robot = FakeRobot(probe, q0)
    # as every executable does after its start-up (snake_msgs_bridge.spin.spin_node): else a
    # full garbage collection of this process (every test module's imports; 150-240 ms here
    # idle, about 1 s on a loaded machine) stalls every thread, the robot's states too
    gc.freeze()
    probe.spin_for(0.3)   # the latched obstacle set and the joint states arrive
    return status, traj, cmds, robot


def _commands(cmds):
    t = stamp_seconds(cmds)
    arr = [joint_state_to_arrays(c, NAMES, require=('position', 'velocity')) for c in cmds]
    return t, np.array([a.position for a in arr]), np.array([a.velocity for a in arr])


def _assert_continuous(t, q, qd):
    """
    Assert no jump between consecutive setpoints.

    Position and velocity change no faster than the limits allow over the time between
    their stamps.
    """
    dt = np.diff(t)[:, None]
    for what, x, limit in (('position', q, MODEL.velocity_limit),
                           ('velocity', qd, MODEL.acceleration_limit)):
        bad = np.abs(np.diff(x, axis=0)) > limit * dt * (1 + 1e-6) + 1e-9
        if bad.any():
            i = int(np.argwhere(bad)[0, 0])
            k = slice(max(i - 3, 0), i + 5)
            raise AssertionError(
                f'{what} step at setpoint {i + 1} of {len(t)}: stamps (s from the first) '
                f'{np.round(t[k] - t[0], 6).tolist()}, positions {np.round(q[k], 6).tolist()}, '
                f'velocities {np.round(qd[k], 6).tolist()}')


def test_request_is_planned_published_and_streamed(probe):
    status, traj, cmds, _ = _start_planner(probe)
    P = paper_circle(10)[:3]
    probe.publish(topics.PLAN_REQUEST, _request(P, 77))
    assert probe.spin_until(lambda: status and traj, 10.0)
    assert status_level(status[0]) == OK, status[0].status[0].message
    values = status_values(status[0])
    assert time_to_ns(status[0].header.stamp) == 77 and time_to_ns(traj[0].header.stamp) == 77
    assert values['start'] == 'joint_states' and float(
        values['min_clearance_m']) >= MODEL.clearance_margin
    arrays = joint_trajectory_to_arrays(
        traj[0], NAMES, require=(
            'positions', 'velocities', 'accelerations'))
    duration = arrays.times[-1]
    assert duration == pytest.approx(float(values['duration_s']))
    assert probe.spin_until(lambda: cmds and np.allclose(
        joint_state_to_arrays(cmds[-1],
                              NAMES).position, arrays.positions[-1], atol=1e-12), duration + 10.0)
    t, q, qd = _commands(cmds)
    assert len(cmds) > 50 * duration  # ~100 Hz, loaded machines allowed for
    _assert_continuous(t, q, qd)
    d, _ = min_clearance(MODEL, q, _default_obstacles())
    assert d.min() >= MODEL.clearance_margin
    tips = frame_poses(MODEL, q)[:, -1, :3, 3]
    assert min(np.linalg.norm(tips - P[1], axis=1)) < 2e-3   # passed the middle via-point


def _default_obstacles():
    from snake_planner.obstacles import load_scene
    return load_scene(scene_path('default'))


@pytest.mark.parametrize('frame, points, reason', [
    ('world', paper_circle(3), 'wrong_frame'),
    ('base_link', [[0.2, float('nan'), 0.1]], 'non_finite'),
    ('base_link', [], 'empty_request'),
    ('base_link', [[0.2, 0.02, 0.13], [1.0, 0.0, 0.1]], 'unreachable'),
    ('base_link', paper_circle(1001), 'too_many_via_points'),
])
def test_bad_requests_get_an_error_and_the_node_keeps_serving(probe, frame, points, reason):
    status, traj, _, _ = _start_planner(probe)
    probe.publish(topics.PLAN_REQUEST, _request(points, 5, frame))
    # the next request after the answer: one sent while an unreachable one is still waiting
    # to be planned would supersede it (WARN superseded: test/test_streaming.py)
    assert probe.spin_until(lambda: status, 10.0)
    probe.publish(topics.PLAN_REQUEST, _request(paper_circle(10)[:1], 6))
    assert probe.spin_until(lambda: len(status) >= 2, 10.0)
    first, second = status
    assert time_to_ns(first.header.stamp) == 5 and status_level(first) == ERROR
    assert status_values(first)['reason'] == reason
    assert time_to_ns(second.header.stamp) == 6 and status_level(second) == OK


def test_a_stream_that_never_applies_the_stop_gets_the_request_an_error(probe, monkeypatch):
    status, _, _, _ = _start_planner(probe)
    waits = []

    def stalled(stream, seq, timeout=HALT_WAIT_S):
        waits.append(timeout)    # as if the stream thread had not got to the stop in time
        return False

    with monkeypatch.context() as m:
        m.setattr(SetpointStream, 'wait_applied', stalled)
        probe.publish(topics.PLAN_REQUEST, _request(paper_circle(10)[:2], 31))
        assert probe.spin_until(lambda: _answer(status, 31), 10.0), 'no answer'
    answer = _answer(status, 31)
    assert status_level(answer) == ERROR and status_values(answer)['reason'] == 'internal_error'
    assert waits == [HALT_WAIT_S]
    probe.publish(topics.PLAN_REQUEST, _request(paper_circle(10)[:2], 32))   # still serving
    assert probe.spin_until(lambda: _answer(status, 32), 10.0)
    assert status_level(_answer(status, 32)) == OK


def test_no_joint_state_yet_is_an_error(probe):
    probe.start(ObstacleNode)
    probe.start(PlannerNode)
    status = probe.subscribe(topics.PLAN_STATUS)
    assert probe.wait_for_subscribers(topics.PLAN_REQUEST)
    probe.spin_for(0.2)
    probe.publish(topics.PLAN_REQUEST, _request(paper_circle(3), 9))
    assert probe.spin_until(lambda: status, 10.0)
    assert status_values(status[0])['reason'] == 'no_joint_state'


def _answer(status, stamp):
    """Return the answer (not a follow-up) to the request stamped `stamp` (ns), or None."""
    return next((s for s in status if time_to_ns(s.header.stamp) == stamp
                 and status_values(s).get('follow_up') != 'true'), None)


def test_new_request_preempts_without_a_jump(probe):
    status, traj, cmds, _ = _start_planner(probe)
    probe.publish(topics.PLAN_REQUEST, _request(paper_circle(10)[:4], 1))
    assert probe.spin_until(lambda: status and len(cmds) > 40, 15.0)
    probe.publish(topics.PLAN_REQUEST, _request(paper_circle(10)[6:8], 2))
    assert probe.spin_until(lambda: len(status) >= 3 and len(traj) >= 2, 10.0)
    by = {time_to_ns(s.header.stamp): [] for s in status}
    for s in status:
        by[time_to_ns(s.header.stamp)].append(status_values(s))
    # the first request: its answer, then one follow-up naming the request that pre-empted it
    assert [v['reason'] for v in by[1]] == ['ok', 'preempted'], by[1]
    assert by[1][1]['follow_up'] == 'true' and by[1][1]['preempted_by'] == '2'
    assert by[1][1]['preempted_by_seq'] == by[2][0]['request_seq']
    assert status_level(next(s for s in status if time_to_ns(s.header.stamp) == 1
                             and status_values(s)['reason'] == 'preempted')) == WARN
    (second,) = [s for s in status if time_to_ns(s.header.stamp) == 2]
    assert status_level(second) == OK and status_values(second)['start'] == 'preempted'
    final = joint_trajectory_to_arrays(traj[-1], NAMES).positions[-1]
    assert probe.spin_until(lambda: np.allclose(joint_state_to_arrays(cmds[-1], NAMES).position,
                                                final,
                                                atol=1e-12), 20.0)
    t, q, qd = _commands(cmds)
    _assert_continuous(t, q, qd)
    assert np.abs(qd[40:]).max() > 0.1   # it was moving when pre-empted


def test_a_preempted_request_is_told_once_when_a_cancel_follows(probe):
    """
    Pre-empted, then the stop made final by an empty request: one follow-up, 'preempted'.

    The cancel's own answer names the running request (cancelled_stamp); the request that
    pre-empted it is answered (planned, then a 'cancelled' follow-up, or cancelled while
    pending); the stream comes to rest and ends.
    """
    status, traj, cmds, _ = _start_planner(probe)
    probe.publish(topics.PLAN_REQUEST, _request(paper_circle(10)[:4], 11))
    assert probe.spin_until(lambda: status and len(cmds) > 40, 15.0)
    probe.publish(topics.PLAN_REQUEST, _request(paper_circle(10)[4:9], 12))
    # the pre-emption's halt is applied at the next setpoint (a cancel before it would
    # replace it: the motion would then end 'cancelled', its one follow-up)
    assert probe.spin_until(lambda: any(status_values(s)['reason'] == 'preempted'
                                        for s in status), 5.0)
    probe.publish(topics.PLAN_REQUEST, _request([], 13))
    assert probe.spin_until(lambda: {11, 12, 13} <= {time_to_ns(s.header.stamp)
                                                     for s in status}, 15.0)
    probe.spin_for(1.5)   # the stop runs to rest; a stray second follow-up would come by now
    by = {}
    for s in status:
        by.setdefault(time_to_ns(s.header.stamp), []).append(s)
    assert [status_values(s)['reason'] for s in by[11]] == ['ok', 'preempted']
    (cancel,) = by[13]
    assert status_level(cancel) == OK and status_values(cancel)['reason'] == 'cancelled'
    reasons = [status_values(s)['reason'] for s in by[12]]
    assert reasons in (['cancelled'], ['ok', 'cancelled']), reasons
    assert status_level(by[12][-1]) == ERROR
    t, q, qd = _commands(cmds)
    _assert_continuous(t, q, qd)
    assert np.all(qd[-1] == 0.0)


def _streaming_with_a_ball_ahead(probe, P, stamp, status, traj, cmds):
    """
    Plan P (stamped `stamp`) and wait until it streams; return (plan, centre).

    centre (m, base_link): the middle of link 4 late in the plan (at 80 % of its time),
    where a ball blocks the rest of the motion but not its first second.
    """
    probe.publish(topics.PLAN_REQUEST, _request(P, stamp))
    assert probe.spin_until(lambda: status and traj and len(cmds) > 20, 15.0)
    plan = joint_trajectory_to_arrays(traj[0], NAMES)
    k = int(np.searchsorted(plan.times, 0.8 * plan.times[-1]))
    frames = frame_poses(MODEL, plan.positions[k])
    return plan, 0.5 * (frames[3, :3, 3] + frames[4, :3, 3])


def test_obstacle_change_stops_and_replans(probe):
    status, traj, cmds, _ = _start_planner(probe)
    P = paper_circle(10)[:5]
    plan, centre = _streaming_with_a_ball_ahead(probe, P, 3, status, traj, cmds)
    early = plan.positions[plan.times < 1.0]
    from snake_planner.obstacles import Obstacle, pose_from_xyz_rpy
    ball = Obstacle(1, 'sphere', pose_from_xyz_rpy(centre), dims=[0.003], ns='added')
    assert min_clearance(MODEL, early, [ball])[0].min() > 0.01
    assert probe.wait_for_subscribers(topics.OBSTACLES_UPDATE)
    probe.publish(topics.OBSTACLES_UPDATE, MarkerArray(markers=[_marker(Marker.SPHERE, 'added', 1,
                                                                        (0.006, 0.006,
                                                                         0.006), tuple(centre))]))
    assert probe.spin_until(lambda: len(status) >= 2, 10.0)
    values = status_values(status[1])
    assert time_to_ns(status[1].header.stamp) == 3 and values['event'] == 'obstacles_changed'
    assert values['reason'] in ('replanned', 'blocked', 'no_transition')
    probe.spin_until(lambda: np.allclose(joint_state_to_arrays(cmds[-1], NAMES).velocity, 0,
                                         atol=1e-12) and
                     len(cmds) > 5, 20.0)
    t, q, qd = _commands(cmds)
    _assert_continuous(t, q, qd)
    d, _ = min_clearance(MODEL, q, _default_obstacles() + (ball,))
    assert d.min() >= MODEL.clearance_margin
    if values['reason'] == 'replanned':
        tips = frame_poses(MODEL, q)[:, -1, :3, 3]
        assert min(np.linalg.norm(tips - P[-1], axis=1)) < 2e-3
    assert not math.isnan(d.min())


def test_a_replan_cancelled_tells_its_request_once(probe):
    """
    An obstacle change begins a re-plan; an empty request cancels it at once.

    The request whose motion was re-planned hears how that motion ended once: 'cancelled'
    (the re-plan cancelled, and the final stop of the same motion adds nothing), or
    'replanned' and then its new motion's 'cancelled' when the re-plan was quicker (the
    usual case here: a re-plan takes under 50 ms), or only the re-plan's failure.
    """
    status, traj, cmds, _ = _start_planner(probe)
    _, centre = _streaming_with_a_ball_ahead(probe, paper_circle(10)[:5], 5, status, traj, cmds)
    assert probe.wait_for_subscribers(topics.OBSTACLES_UPDATE)
    probe.publish(topics.OBSTACLES_UPDATE, MarkerArray(markers=[_marker(
        Marker.SPHERE, 'added', 1, (0.006, 0.006, 0.006), tuple(centre))]))
    probe.spin_for(0.05)  # the node takes the set and begins the re-plan (a few ms here)
    probe.publish(topics.PLAN_REQUEST, _request([], 6))
    assert probe.spin_until(lambda: _answer(status, 6) is not None, 10.0)
    probe.spin_for(1.5)   # the stop runs to rest; a second follow-up would come by now
    follow = [status_values(s)['reason'] for s in status
              if time_to_ns(s.header.stamp) == 5 and status_values(s).get('follow_up') == 'true']
    print('follow-ups of the re-planned request:', follow)
    assert follow in (['cancelled'], ['replanned', 'cancelled'], ['blocked'],
                      ['no_transition']), follow


def test_obstacle_blocking_a_remaining_via_point_stops_the_robot(probe):
    status, traj, cmds, _ = _start_planner(probe)
    P = paper_circle(10)[:5]
    probe.publish(topics.PLAN_REQUEST, _request(P, 4))
    assert probe.spin_until(lambda: status and traj and len(cmds) > 20, 15.0)
    assert probe.wait_for_subscribers(topics.OBSTACLES_UPDATE)
    # a ball swallowing the last via-point: no re-plan can reach it
    probe.publish(topics.OBSTACLES_UPDATE, MarkerArray(markers=[_marker(Marker.SPHERE, 'added', 2,
                                                                        (0.03, 0.03,
                                                                         0.03), tuple(P[-1]))]))
    assert probe.spin_until(lambda: len(status) >= 2, 10.0)
    values = status_values(status[1])
    assert status_level(status[1]) == ERROR and values['reason'] == 'blocked'
    assert values['event'] == 'obstacles_changed' and values['obstacle'] == 'added/2'
    assert probe.spin_until(lambda: np.allclose(joint_state_to_arrays(cmds[-1], NAMES).velocity,
                                                0, atol=1e-12),
                            10.0)
    n = len(cmds)
    probe.spin_for(0.3)
    assert len(cmds) == n   # stopped: no more setpoints
    t, q, qd = _commands(cmds)
    _assert_continuous(t, q, qd)
    tips = frame_poses(MODEL, q)[:, -1, :3, 3]
    assert min(np.linalg.norm(tips - P[-1], axis=1)) > 0.015   # never reached the swallowed point


def _move_to_rest(probe, status, traj, cmds, points, stamp_ns):
    """
    Plan a request, stream it to its end (and the motion's last tick, which the robot follows).

    The last setpoint.
    """
    probe.publish(topics.PLAN_REQUEST, _request(points, stamp_ns))
    assert probe.spin_until(lambda: status and traj, 10.0)
    end = joint_trajectory_to_arrays(traj[-1], NAMES).positions[-1]
    assert probe.spin_until(
        lambda: cmds and np.allclose(joint_state_to_arrays(cmds[-1], NAMES).position, end,
                                     atol=1e-12), 20.0)
    # near its end a cycloid is within 1e-12 of it a tick before the motion ends
    probe.spin_for(0.1)
    return end


def test_a_request_after_our_motion_starts_from_its_last_setpoint(probe):
    status, traj, cmds, robot = _start_planner(probe)
    end = _move_to_rest(probe, status, traj, cmds, paper_circle(10)[:1], 21)
    # the robot still lags the setpoint: a new motion must not jump back to where it is
    robot.q = end - 0.01
    probe.spin_for(0.2)
    probe.publish(topics.PLAN_REQUEST, _request(paper_circle(10)[1:2], 22))
    assert probe.spin_until(lambda: len(status) >= 2 and len(traj) >= 2, 10.0)
    assert status_values(status[1])['start'] == 'last_setpoint'
    np.testing.assert_array_equal(joint_trajectory_to_arrays(traj[-1], NAMES).positions[0], end)
    end2 = joint_trajectory_to_arrays(traj[-1], NAMES).positions[-1]
    assert probe.spin_until(lambda: np.allclose(joint_state_to_arrays(cmds[-1], NAMES).position,
                                                end2,
                                                atol=1e-12), 20.0)
    # near its end a cycloid is within 1e-12 of it a tick before the motion ends
    probe.spin_for(0.1)
    t, q, qd = _commands(cmds)
    _assert_continuous(t, q, qd)
    # another node commands the robot: our setpoint no longer says where it is
    probe.publish(topics.JOINT_COMMAND, arrays_to_joint_state(NAMES, end2, stamp_ns=5))
    probe.spin_for(0.1)
    robot.q = end2 - 0.01
    probe.spin_for(0.2)
    probe.publish(topics.PLAN_REQUEST, _request(paper_circle(10)[:1], 23))
    assert probe.spin_until(lambda: len(status) >= 3, 10.0)
    assert status_values(status[2])['start'] == 'joint_states'


TIMEOUT, TICK = 0.5, 0.01   # planner_node's defaults: joint_state_timeout (s), 1 / rate_hz (s)
LOADED = 0.05               # allowance (s) for a loaded machine delivering a state or a tick late


def test_stale_joint_states_stream_a_stop_and_the_next_plan_starts_from_fresh_ones(probe):
    status, traj, cmds, robot = _start_planner(probe)
    probe.publish(topics.PLAN_REQUEST, _request(paper_circle(10)[:4], 31))
    assert probe.spin_until(lambda: status and len(cmds) > 20, 15.0)
    assert status_level(
        status[0]) == OK and float(
        status_values(
            status[0])['motion_duration_s']) > 2.0
    robot.alive = False                                   # robot_node dies mid-motion
    assert probe.spin_until(lambda: len(status) >= 2, 5.0)
    values = status_values(status[1])
    assert status_level(status[1]) == ERROR and values['reason'] == 'stale_joint_states'
    assert time_to_ns(status[1].header.stamp) == 31      # the running request's
    assert TIMEOUT < float(values['joint_state_age_s']) <= TIMEOUT + TICK + LOADED
    probe.spin_for(0.1)   # the last setpoint, sent before the status, may arrive after it
    n = len(cmds)
    probe.spin_for(0.3)
    assert len(cmds) == n, 'commands after the stop'
    t, q, qd = _commands(cmds)
    # a controlled stop: streamed from the detection on, to rest, within the limits; then silence
    stop_s = float(values['stop_duration_s'])
    assert 0.0 < stop_s and t[-1] <= seconds(robot.last_ns) + TIMEOUT + TICK + LOADED + stop_s
    assert np.all(qd[-1] == 0.0) and np.abs(qd[:-1]).max() > 0.0
    _assert_continuous(t, q, qd)
    _assert_limits(cmds)
    # while the states are stale a request is refused, not planned from the last one
    probe.publish(topics.PLAN_REQUEST, _request(paper_circle(10)[6:7], 32))
    assert probe.spin_until(lambda: len(status) >= 3, 5.0)
    assert time_to_ns(status[2].header.stamp) == 32 and status_level(status[2]) == ERROR
    assert status_values(status[2])['reason'] == 'stale_joint_states' and len(
        traj) == 1 and len(cmds) == n
    # the robot is back at its initial pose (a restarted robot_node), not where the old one stood
    robot.q, robot.alive = np.zeros(6), True
    assert probe.spin_until(lambda: seconds(robot.last_ns) > t[-1], 1.0)
    back = robot.last_ns
    probe.spin_for(0.1)
    probe.publish(topics.PLAN_REQUEST, _request(paper_circle(10)[6:7], 33))
    assert probe.spin_until(lambda: len(status) >= 4 and len(traj)
                            >= 2 and len(cmds) > n + 10, 10.0)
    assert time_to_ns(status[3].header.stamp) == 33 and status_level(status[3]) == OK
    assert status_values(status[3])['start'] == 'joint_states'
    np.testing.assert_array_equal(joint_trajectory_to_arrays(
        traj[-1], NAMES).positions[0], np.zeros(6))
    # no jump from the reported state: the new commands continue it within the limits
    t2, q2, qd2 = _commands(cmds[n:])
    _assert_continuous(np.r_[seconds(back), t2], np.vstack([np.zeros(6), q2]),
                       np.vstack([np.zeros(6), qd2]))
    assert [time_to_ns(s.header.stamp) for s in status].count(31) == 2   # one stale status for it


def test_a_robot_back_after_stale_states_is_not_resumed_from_the_last_setpoint(probe):
    status, traj, cmds, robot = _start_planner(probe)
    end = _move_to_rest(probe, status, traj, cmds, paper_circle(10)[:1], 41)
    robot.alive = False                                   # dies while the planner is idle
    probe.spin_for(TIMEOUT + 0.2)
    assert len(status) == 1                               # no request ran: nothing to report
    # back within resume_tolerance of the last setpoint, yet where the robot says it is counts
    back = end - 0.01 * np.sign(end)                    # towards 0: inside the limits
    robot.q, robot.alive = back, True
    probe.spin_for(0.2)
    probe.publish(topics.PLAN_REQUEST, _request(paper_circle(10)[1:2], 42))
    assert probe.spin_until(lambda: len(status) >= 2 and len(traj) >= 2, 10.0)
    assert status_level(status[1]) == OK and status_values(status[1])['start'] == 'joint_states'
    np.testing.assert_array_equal(joint_trajectory_to_arrays(traj[-1], NAMES).positions[0], back)


def _assert_limits(cmds):
    """
    Assert the position, velocity and acceleration limits on the commands.

    Velocity and acceleration by finite differences of the commanded positions at their
    exact (nanosecond) stamps: a first divided difference is a mean velocity, twice a second
    one a mean acceleration, neither above the true peak.
    """
    ns = np.array([time_to_ns(c.header.stamp) for c in cmds], dtype=np.int64)
    t = (ns - ns[0]) * 1e-9
    q = np.array([joint_state_to_arrays(c, NAMES).position for c in cmds])
    assert np.all(q >= MODEL.lower - 1e-12) and np.all(q <= MODEL.upper + 1e-12)
    v = np.diff(q, axis=0) / np.diff(t)[:, None]
    a = 2 * np.diff(v, axis=0) / (t[2:] - t[:-2])[:, None]
    assert np.all(np.abs(v) <= MODEL.velocity_limit * (1 + 1e-6)
                  + 1e-12), (np.abs(v) / MODEL.velocity_limit).max()
    assert np.all(np.abs(a) <= MODEL.acceleration_limit * (1 + 1e-3)
                  ), (np.abs(a) / MODEL.acceleration_limit).max()


def _closest_tip_distances(q, points):
    tips = frame_poses(MODEL, q)[:, -1, :3, 3]
    return np.array([np.linalg.norm(tips - p, axis=1).min() for p in points])


def test_smooth_profile_passes_the_via_points_within_limits_and_preempts_continuously(probe):
    status, traj, cmds, _ = _start_planner(probe, profile='smooth')
    P1, P2 = paper_circle(10)[:5], paper_circle(10)[6:9]
    probe.publish(topics.PLAN_REQUEST, _request(P1, 51))
    assert probe.spin_until(lambda: status and traj, 10.0)
    assert status_level(status[0]) == OK, status[0].status[0].message
    values = status_values(status[0])
    assert values['profile'] == 'smooth' and 'smooth_refused' not in values
    assert values['start'] == 'joint_states'
    first = joint_trajectory_to_arrays(
        traj[0], NAMES, require=(
            'positions', 'velocities', 'accelerations'))
    assert first.times[-1] == pytest.approx(float(values['duration_s'])) == pytest.approx(
        float(values['smooth_duration_s']))
    assert float(values['min_clearance_m']) >= MODEL.clearance_margin
    # the published samples hold every via-point exactly, passed in motion (no
    # stop before the last)
    k = [int(np.argmin(np.linalg.norm(frame_poses(MODEL, first.positions)[:, -1, :3, 3] - p,
                                      axis=1)))
         for p in P1]
    np.testing.assert_allclose(frame_poses(MODEL, first.positions[k])[:, -1, :3, 3], P1, atol=1e-6)
    assert np.all(np.max(np.abs(first.velocities[k[:-1]]) / MODEL.velocity_limit, axis=1) > 0.05)
    # pre-empted past the third via-point, in full motion
    t_pass = first.times[k[2]] + 0.05
    assert t_pass < first.times[k[3]]

    def elapsed() -> float:
        return (time_to_ns(cmds[-1].header.stamp)
                - time_to_ns(cmds[0].header.stamp)) * 1e-9 if cmds else 0.0

    assert probe.spin_until(lambda: elapsed() > t_pass, first.times[-1] + 5.0)
    moving = np.abs(joint_state_to_arrays(cmds[-1], NAMES).velocity).max()
    n_before = len(cmds)
    probe.publish(topics.PLAN_REQUEST, _request(P2, 52))
    assert probe.spin_until(lambda: _answer(status, 52) is not None and len(traj) >= 2, 10.0)
    second = _answer(status, 52)
    assert status_level(second) == OK, second.status[0].message
    values2 = status_values(second)
    # the first request was told that this one pre-empted it
    (told,) = [s for s in status if time_to_ns(s.header.stamp) == 51
               and status_values(s).get('follow_up') == 'true']
    assert status_values(told)['reason'] == 'preempted'
    assert status_values(told)['preempted_by'] == '52'
    assert values2['start'] == 'preempted' and values2['profile'] == 'smooth'
    final = joint_trajectory_to_arrays(traj[-1], NAMES).positions[-1]
    assert probe.spin_until(lambda: np.allclose(joint_state_to_arrays(cmds[-1], NAMES).position,
                                                final,
                                                atol=1e-12), 20.0)
    probe.spin_for(0.1)
    assert moving > 0.1
    t, q, qd = _commands(cmds)
    _assert_continuous(t, q, qd)
    _assert_limits(cmds)
    assert np.all(np.abs(qd) <= MODEL.velocity_limit * (1 + 1e-9))
    assert np.all(_closest_tip_distances(q[:n_before], P1[:3]) < 2e-3)    # streamed through them
    assert np.all(_closest_tip_distances(q[n_before:], P2) < 2e-3)
    d, _ = min_clearance(MODEL, q, _default_obstacles())
    assert d.min() >= MODEL.clearance_margin


def test_an_obstacle_blocking_the_rest_of_a_smooth_motion_stops_it_within_limits_and_replans(
        probe):
    status, traj, cmds, _ = _start_planner(probe, profile='smooth')
    P = paper_circle(10)[:5]
    probe.publish(topics.PLAN_REQUEST, _request(P, 53))
    assert probe.spin_until(lambda: status and traj and len(cmds) > 20, 15.0)
    assert status_values(status[0])['profile'] == 'smooth'
    plan = joint_trajectory_to_arrays(traj[0], NAMES)
    # a ball on link 4 of the smooth motion late in it, clear of its first second
    k = int(np.searchsorted(plan.times, 0.8 * plan.times[-1]))
    frames = frame_poses(MODEL, plan.positions[k])
    centre = 0.5 * (frames[3, :3, 3] + frames[4, :3, 3])
    from snake_planner.obstacles import Obstacle, pose_from_xyz_rpy
    ball = Obstacle(1, 'sphere', pose_from_xyz_rpy(centre), dims=[0.003], ns='added')
    assert min_clearance(MODEL, plan.positions[plan.times < 1.0], [ball])[0].min() > 0.01
    assert min_clearance(MODEL, plan.positions[k:k + 1],
                         [ball])[0].min() < 0   # the rest would hit it
    assert probe.wait_for_subscribers(topics.OBSTACLES_UPDATE)
    probe.publish(topics.OBSTACLES_UPDATE, MarkerArray(markers=[_marker(Marker.SPHERE, 'added', 1,
                                                                        (0.006, 0.006,
                                                                         0.006), tuple(centre))]))
    assert probe.spin_until(lambda: len(status) >= 2 and len(traj) >= 2, 10.0)
    values = status_values(status[1])
    assert time_to_ns(status[1].header.stamp) == 53 and values['event'] == 'obstacles_changed'
    assert status_level(
        status[1]) == OK and values['reason'] == 'replanned', status[1].status[0].message
    assert values['profile'] in ('smooth', 'stop_at_via_points')
    replanned = joint_trajectory_to_arrays(traj[-1], NAMES).positions[-1]
    assert probe.spin_until(lambda: np.allclose(joint_state_to_arrays(cmds[-1], NAMES).position,
                                                replanned,
                                                atol=1e-12), 20.0)
    probe.spin_for(0.1)
    t, q, qd = _commands(cmds)
    _assert_continuous(t, q, qd)
    _assert_limits(cmds)
    d, _ = min_clearance(MODEL, q, _default_obstacles() + (ball,))
    assert d.min() >= MODEL.clearance_margin
    assert _closest_tip_distances(q, P[-1:])[0] < 2e-3


def test_a_smooth_refusal_streams_the_per_via_point_motion_and_says_so(probe):
    status, traj, cmds, _ = _start_planner(probe, profile='smooth')
    end = _move_to_rest(probe, status, traj, cmds, paper_circle(10)[:1], 54)
    # the same point again: the plan does not move, so there is no curve to fit
    probe.publish(topics.PLAN_REQUEST, _request(paper_circle(10)[:1], 55))
    assert probe.spin_until(lambda: len(status) >= 2 and len(traj) >= 2, 10.0)
    values = status_values(status[1])
    assert status_level(status[1]) == OK and values['start'] == 'last_setpoint'
    assert values['profile'] == 'stop_at_via_points'
    assert values['smooth_refused'] == 'too_few_waypoints'
    assert 'smooth refused' in status[1].status[0].message
    np.testing.assert_array_equal(joint_trajectory_to_arrays(traj[-1], NAMES).positions[-1], end)


def test_an_unknown_profile_is_refused_at_start(probe):
    with pytest.raises(ValueError,
                       match="profile must be one of \\['stop_at_via_points', 'smooth'\\]"):
        probe.start(PlannerNode, profile='fastest')


def test_the_command_writer_keeps_a_fifth_of_a_second_of_setpoints(probe):
    """At 1000 Hz 200 setpoints (the topic's 10 are 10 ms), reliability as the topic's."""
    node = probe.start(PlannerNode, rate_hz=1000.0)
    name = '/' + topics.JOINT_COMMAND.name
    pubs = [p for p in node.publishers if p.topic_name == name]
    assert [p.qos_profile.depth for p in pubs] == [200]
    assert pubs[0].qos_profile.reliability == topics.JOINT_COMMAND.qos.reliability
    assert pubs[0].qos_profile.durability == topics.JOINT_COMMAND.qos.durability
