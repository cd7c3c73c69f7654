"""
Every parameter of every node does what docs/nodes.md says.

Each live one, set at run time through the node's /<node>/set_parameters service
(rcl_interfaces/srv/SetParameters, what `ros2 param set` calls), changes what the node then does,
seen on its topics; bad values (NaN, out of range, wrong size or choice) are refused with a reason
and change nothing; every read-only one is refused with the reason.

Nodes run in-process with a probe on one private context; the probe plays the clients
(and the robot, where a node needs /joint_states). Expected answers come from the
robot's FK (snake_description), finite differences of it, scene files and the IK core
called directly with the new settings.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import signal
import time

from geometry_msgs.msg import Point, Pose, PoseArray, Twist
from nodes_table import build_nodes, close, construction_overrides, node_classes
import numpy as np
import pytest
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from snake_description import default_model, tip_position
from snake_description.model import default_model_path
from snake_description.paths import paper_circle
from snake_dynamics.robot_node import RobotNode
from snake_dynamics.torque_node import TorqueNode
from snake_kinematics.geometric import default_weights, solve
from snake_kinematics.ik_node import IkNode
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import ERROR, OK, status_level, status_values
from snake_msgs_bridge.geometry import array_to_point_stamped
from snake_msgs_bridge.joint_state import arrays_to_joint_state, joint_state_to_arrays
from snake_msgs_bridge.markers import marker_array_to_specs
from snake_msgs_bridge.parameters import registry_of
from snake_msgs_bridge.stamps import ns_to_time, time_to_ns
from snake_msgs_bridge.testing.probe import Probe
from snake_msgs_bridge.trajectory import arrays_to_joint_trajectory, joint_trajectory_to_arrays
from snake_planner.obstacle_markers import obstacles_from_specs
from snake_planner.obstacle_node import ObstacleNode
from snake_planner.obstacles import load_scene, scene_path
from snake_planner.planner_node import PlannerNode
from snake_planner.teleop_node import TeleopNode
import yaml

MODEL = default_model()
NAMES = MODEL.joint_names
# random configurations inside half the joint ranges: targets the IK answers quickly
MILD_LOWER = MODEL.lower + 0.25 * (MODEL.upper - MODEL.lower)
MILD_UPPER = MODEL.upper - 0.25 * (MODEL.upper - MODEL.lower)

#: Every live parameter, and the test below that sets it and sees its effect.
EFFECTS = {
    'robot_node': {'velocity_timeout'},
    'ik_node': {
        'insertion_mode',
        'insertion_value',
        'seed',
        'seed_from_last_solution',
        'weights',
        'tolerance_m',
        'dls_fallback',
    },
    'torque_node': {'tip_wrench'},
    'obstacle_node': {'scene'},
    'planner_node': {
        'speed_scale',
        'profile',
        'sample_dt',
        'insertion',
        'n_h',
        'max_via_points',
        'margin',
        'resume_tolerance',
        'joint_state_timeout',
        'require_obstacles',
        'plan_timeout',
    },
    'teleop_node': {'speed_scale', 'status_period', 'require_obstacles', 'joint_state_timeout'},
    # test/test_viewer_page.py::test_clearance_margin_is_live_and_checked (shells redrawn in
    # the page)
    'viewer': {'clearance_margin'},
}


class Rig:
    """A probe plus in-process nodes on its executor, and a parameter client per node."""

    def __init__(self):
        self.probe = Probe('parameters_probe')
        self.nodes = []
        self._clients = {}

    def start(self, cls, **params):
        node = cls(
            context=self.probe.context,
            parameter_overrides=[Parameter(k, value=v) for k, v in params.items()],
        )
        self.probe.add_node(node)
        self.nodes.append(node)
        return node

    def set(self, node, **values):  # noqa: A003 (the parameter service's verb)
        """Set parameters through /<node>/set_parameters; {name: SetParametersResult}."""
        name = node.get_fully_qualified_name()
        if name not in self._clients:
            self._clients[name] = self.probe.node.create_client(
                SetParameters, f'{name}/set_parameters'
            )
        client = self._clients[name]
        assert client.wait_for_service(timeout_sec=10.0)
        request = SetParameters.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        )
        future = client.call_async(request)
        assert self.probe.spin_until(future.done, 10.0)
        return dict(zip(values, future.result().results))

    def set_ok(self, node, **values):
        for name, result in self.set(node, **values).items():
            assert result.successful, (name, result.reason)

    def close(self):
        for node in self.nodes:
            node.destroy_node()
        self.probe.close()


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


# ------------------------------------------------------------------ the whole set


def test_every_live_parameter_has_an_effect_test_and_read_only_ones_are_refused(rig, tmp_path):
    live_found = {}
    nodes = build_nodes(rig.probe.context, tmp_path)
    try:
        for node in nodes:
            rig.probe.add_node(node)
        for node in nodes:
            reg = registry_of(node)
            live = {n for n in reg.names if reg.is_live(n)}
            live_found[node.get_name()] = live
            read_only = [n for n in reg.names if not reg.is_live(n)]
            before = {n: _value(node, n) for n in reg.names}
            results = {}
            for n in read_only:  # the value it has: refused all the same
                value = before[n] if before[n] is not None else ['x']
                results.update(rig.set(node, **{n: value}))
            for n, result in results.items():
                assert not result.successful and 'read-only' in result.reason, (
                    node.get_name(),
                    n,
                    result.reason,
                )
            for n in live:  # bad values: refused with a reason, nothing changes
                for bad in _bad_values(node, n, before[n]):
                    result = rig.set(node, **{n: bad})[n]
                    assert not result.successful and result.reason, (node.get_name(), n, bad)
            after = {n: _value(node, n) for n in reg.names}
            assert _same(after, before), node.get_name()
    finally:
        for node in nodes:
            rig.probe.executor.remove_node(node)
            close(node)
    assert {k: v for k, v in live_found.items() if v} == EFFECTS


def _value(node, name):
    return node.get_parameter_or(name, Parameter(name, Parameter.Type.NOT_SET)).value


def _same(a: dict, b: dict) -> bool:
    return all(
        np.array_equal(np.asarray(a[k], dtype=object), np.asarray(b[k], dtype=object)) for k in a
    )


def _bad_values(node, name, value):
    d = node.describe_parameter(name)
    if isinstance(value, bool):
        return ['yes']  # wrong type
    if isinstance(value, float):
        bad = [math.nan, math.inf]
        if d.floating_point_range:
            bad.append(d.floating_point_range[0].to_value + 1.0)
        return bad
    if isinstance(value, int):
        return [d.integer_range[0].to_value + 1] if d.integer_range else ['one']
    if isinstance(value, str):
        return ['no such thing.yaml' if name == 'scene' else 'bogus']
    values = list(value)
    return [values + [0.0], [math.nan] + values[1:]]  # wrong size; NaN


# ------------------------------------------------------------------ robot_node


def _settled(probe, states, joint, within=1e-6, timeout=10.0):
    """Spin until joint `joint` of /joint_states stops moving; its value."""
    last = [None]

    def still():
        if len(states) < 20:
            return False
        q = [joint_state_to_arrays(s, NAMES).position[joint] for s in states[-20:]]
        last[0] = q[-1]
        return max(q) - min(q) < within

    assert probe.spin_until(still, timeout)
    return last[0]


def test_robot_node_velocity_timeout(rig):
    robot = rig.start(RobotNode)
    probe = rig.probe
    states = probe.subscribe(topics.JOINT_STATES)
    assert probe.wait_for_subscribers(topics.JOINT_COMMAND)
    v = 0.5  # rad/s on 'plane'; the setpoint moves v * velocity_timeout, then holds

    def reach(timeout_s):
        cmd = arrays_to_joint_state(NAMES, np.zeros(6), np.zeros(6), stamp_ns=1)
        for _ in range(10):  # back to 0 first
            probe.publish(topics.JOINT_COMMAND, cmd)
            probe.spin_for(0.3)
            if abs(_settled(probe, states, 1)) < 1e-9:
                break
        assert abs(_settled(probe, states, 1)) < 1e-9
        cmd = arrays_to_joint_state(NAMES, np.zeros(6), np.array([0, v, 0, 0, 0, 0.0]), stamp_ns=2)
        probe.publish(topics.JOINT_COMMAND, cmd)
        # moving first (a loaded machine can hold the command or the states back longer than
        # the coast), then still where the coast ended
        assert probe.spin_until(lambda: abs(joint_state_to_arrays(
            states[-1], NAMES).position[1]) > 1e-4, 10.0)
        probe.spin_for(timeout_s + 0.1)
        return _settled(probe, states, 1)

    assert reach(0.1) == pytest.approx(v * 0.1, abs=5e-3)
    rig.set_ok(robot, velocity_timeout=0.4)
    assert reach(0.4) == pytest.approx(v * 0.4, abs=5e-3)


# ------------------------------------------------------------------ ik_node


class IkClient:

    def __init__(self, rig, node, warm_up=None):
        self.rig, self.node, self.stamp = rig, node, 100
        self.sols, self.stats = rig.probe.subscribe(topics.IK_SOLUTION), rig.probe.subscribe(
            topics.IK_STATUS
        )
        assert rig.probe.wait_for_subscribers(topics.IK_REQUEST)
        assert rig.probe.spin_until(
            lambda: rig.probe.node.count_publishers(topics.IK_STATUS.name) >= 1, 5.0
        )
        for _ in range(20):  # graph-visible is not matched: warm up until an answer arrives
            if (
                self.ask(
                    tip_position(MODEL, np.zeros(6)) if warm_up is None else warm_up, timeout=0.5
                )
                is not None
            ):
                break

    def ask(self, p, timeout=10.0):
        """(status values, solution q or None) for target p, or None on timeout."""
        self.stamp += 1
        stamp = self.stamp
        self.rig.probe.publish(
            topics.IK_REQUEST, array_to_point_stamped(p, stamp, topics.BASE_FRAME)
        )
        mine = list(self.stats)
        if not self.rig.probe.spin_until(
            lambda: any(time_to_ns(s.header.stamp) == stamp for s in self.stats[len(mine):]),
            timeout,
        ):
            return None
        status = next(s for s in self.stats if time_to_ns(s.header.stamp) == stamp)
        self.rig.probe.spin_for(0.02)
        q = [
            joint_state_to_arrays(s, NAMES).position
            for s in self.sols
            if time_to_ns(s.header.stamp) == stamp
        ]
        return status_values(status), (q[0] if q else None), status_level(status)


def _differing(rng, make, tries=500):
    """Return the first (target, a, b) from make(rng) whose IK answers differ (a, b: kwargs)."""
    for _ in range(tries):
        p, a, b = make(rng)
        try:
            qa, qb = solve(MODEL, p, **a).q, solve(MODEL, p, **b).q
        except ValueError:
            continue
        if np.max(np.abs(qa - qb)) > 1e-3:
            return p, a, b, qa, qb
    raise AssertionError('no differing case found')


def test_ik_node_insertion_mode_and_value(rig):
    ik = IkClient(rig, rig.start(IkNode))
    q = np.array([0.0005, 0.3, 0.4, -0.3, 0.5, 0.2])
    p = tip_position(MODEL, q)
    values, sol, level = ik.ask(p)
    assert level == OK and sol[0] == pytest.approx(0.0)  # free: the seed's insertion kept
    rig.set_ok(ik.node, insertion_mode='held', insertion_value=0.0015)
    values, sol, level = ik.ask(p)
    assert level == OK and sol[0] == 0.0015 and float(values['insertion']) == 0.0015
    np.testing.assert_allclose(tip_position(MODEL, sol), p, atol=1e-9)
    assert not rig.set(ik.node, insertion_value=0.01)[
        'insertion_value'
    ].successful  # beyond the joint


def test_ik_node_seed_weights_and_seed_from_last_solution(rig):
    ik = IkClient(rig, rig.start(IkNode))
    rng = np.random.default_rng(7)

    def two_seeds(rng):
        q, s = rng.uniform(MILD_LOWER, MILD_UPPER, size=(2, 6))
        return tip_position(MODEL, q), {'seed': np.zeros(6)}, {'seed': s}

    p, _, b, q_zero, q_seeded = _differing(rng, two_seeds)
    assert np.allclose(ik.ask(p)[1], q_zero, atol=1e-9)
    rig.set_ok(ik.node, seed=[float(v) for v in b['seed']])
    assert np.allclose(ik.ask(p)[1], q_seeded, atol=1e-9)

    w_new = np.array([1e-6, 10.0, 1e-3, 1e-3, 1e-3, 1e-3])

    def two_weights(rng):
        q = rng.uniform(MILD_LOWER, MILD_UPPER)
        return tip_position(MODEL, q), {'seed': b['seed']}, {'seed': b['seed'], 'weights': w_new}

    p, _, _, q_default, q_weighted = _differing(rng, two_weights)
    assert np.allclose(ik.ask(p)[1], q_default, atol=1e-9)
    rig.set_ok(ik.node, weights=[float(v) for v in w_new])
    assert np.allclose(ik.ask(p)[1], q_weighted, atol=1e-9)
    rig.set_ok(ik.node, weights=[float(v) for v in default_weights(MODEL)])

    # seed_from_last_solution: without /joint_states, the previous answer seeds the next
    prev = ik.ask(p)[1]
    for _ in range(500):
        q1, q2 = rng.uniform(MILD_LOWER, MILD_UPPER, size=(2, 6))
        p1, p2 = tip_position(MODEL, q1), tip_position(MODEL, q2)
        try:
            first = solve(MODEL, p1, seed=prev).q
            chained, unchained = solve(MODEL, p2, seed=first).q, solve(MODEL, p2, seed=b['seed']).q
        except ValueError:
            continue
        if np.max(np.abs(chained - unchained)) > 1e-3:
            break
    else:
        raise AssertionError('no case where the seed matters')
    rig.set_ok(ik.node, seed_from_last_solution=True)
    np.testing.assert_allclose(ik.ask(p1)[1], first, atol=1e-9)
    np.testing.assert_allclose(ik.ask(p2)[1], chained, atol=1e-9)


def test_ik_node_tolerance(rig):
    ik = IkClient(rig, rig.start(IkNode))
    rng = np.random.default_rng(3)
    for _ in range(200):  # a target whose answer has a measurable error
        p = tip_position(MODEL, rng.uniform(MILD_LOWER, MILD_UPPER))
        answer = ik.ask(p)
        if answer is not None and answer[2] == OK and float(answer[0]['error_m']) > 0.0:
            values = answer[0]
            break
    error = float(values['error_m'])
    rig.set_ok(ik.node, tolerance_m=error / 2)
    values, sol, level = ik.ask(p)
    assert level == ERROR and values['reason'] == 'tolerance' and sol is None
    rig.set_ok(ik.node, tolerance_m=error * 2)
    assert ik.ask(p)[2] == OK


def test_ik_node_dls_fallback(rig, tmp_path):
    doc = yaml.safe_load(default_model_path().read_text())
    for j in doc['joints']:  # no member of the geometric family in limits (see test_geometric_ik)
        if j['name'] in ('bend_2', 'bend_4'):
            j['limits']['lower'], j['limits']['upper'] = {
                'bend_2': (0.5, 1.0),
                'bend_4': (-0.2, 0.2),
            }[j['name']]
    model_file = tmp_path / 'narrowed.yaml'
    model_file.write_text(yaml.safe_dump(doc))
    from snake_description.model import load_model

    narrow = load_model(model_file)
    q = np.random.default_rng(13).uniform(narrow.lower, narrow.upper)
    p = tip_position(narrow, q)
    ik = IkClient(
        rig,
        rig.start(
            IkNode,
            model_file=str(model_file),
            seed=[float(v) for v in np.clip(q + 0.05, narrow.lower, narrow.upper)],
        ),
        warm_up=p,
    )
    values, sol, level = ik.ask(p)
    assert level == OK and values['method'] == 'dls'
    rig.set_ok(ik.node, dls_fallback=False)
    values, sol, level = ik.ask(p)
    assert level == ERROR and values['reason'] == 'joint_limits'


# ------------------------------------------------------------------ torque_node


def test_torque_node_tip_wrench_adds_j_transpose_f(rig):
    node = rig.start(TorqueNode)
    probe = rig.probe
    torques = probe.subscribe(topics.DYNAMICS_TORQUES)
    assert probe.wait_for_subscribers(topics.DYNAMICS_REQUEST)
    q = np.array([0.001, 0.4, 0.5, -0.6, 0.3, 0.2])

    def effort(stamp):
        msg = arrays_to_joint_trajectory(NAMES, np.array([0.0]), q[None, :], stamp_ns=stamp)
        n = len(torques)
        for _ in range(20):  # the first may go out before the match
            probe.publish(topics.DYNAMICS_REQUEST, msg)
            if probe.spin_until(lambda: len(torques) > n, 1.0):
                break
        return np.array(torques[-1].points[0].effort)

    tau0 = effort(1)
    f = np.array([0.3, -0.2, 0.5])
    rig.set_ok(node, tip_wrench=[*map(float, f), 0.0, 0.0, 0.0])
    tau1 = effort(2)
    h = 1e-7  # J_v by central differences of the tip position (FK, not the dynamics code)
    J = np.array(
        [
            (tip_position(MODEL, q + h * e) - tip_position(MODEL, q - h * e)) / (2 * h)
            for e in np.eye(6)
        ]
    ).T
    np.testing.assert_allclose(tau1 - tau0, J.T @ f, atol=1e-6)


# ------------------------------------------------------------------ obstacle_node


def _obstacle_count(msg):
    specs, rejected = marker_array_to_specs(msg, topics.BASE_FRAME)
    assert not rejected
    return len(obstacles_from_specs(specs))


def test_obstacle_node_scene_reloads(rig):
    node = rig.start(ObstacleNode)
    probe = rig.probe
    sets, statuses = probe.subscribe(topics.OBSTACLES), probe.subscribe(topics.OBSTACLES_STATUS)
    assert probe.spin_until(lambda: sets, 5.0)
    assert _obstacle_count(sets[-1]) == len(load_scene(scene_path('default')))
    for scene in ('empty', 'cluttered'):
        n = len(sets)
        rig.set_ok(node, scene=scene)
        assert probe.spin_until(lambda: len(sets) > n and statuses, 5.0)
        assert _obstacle_count(sets[-1]) == len(load_scene(scene_path(scene)))
        assert status_values(statuses[-1])['reason'] == 'scene_loaded'
    n = len(sets)
    result = rig.set(node, scene='/nowhere/scene.yaml')['scene']
    assert not result.successful and 'cannot load the scene' in result.reason
    probe.spin_for(0.2)
    assert len(sets) == n and node.get_parameter('scene').value == 'cluttered'


# ------------------------------------------------------------------ planner_node


class PlannerClient:
    """The probe as the robot (fixed /joint_states at q0, while `alive`) and the client."""

    def __init__(self, rig, node, q0=np.zeros(6)):
        self.rig, self.node, self.q0, self.alive, self.stamp = rig, node, q0, True, 1000
        probe = rig.probe
        self.status, self.traj = probe.subscribe(topics.PLAN_STATUS), probe.subscribe(
            topics.PLAN_TRAJECTORY
        )
        assert probe.wait_for_subscribers(topics.JOINT_STATES) and probe.wait_for_subscribers(
            topics.PLAN_REQUEST
        )
        probe.node.create_timer(0.02, self._states)
        probe.spin_for(0.3)

    def _states(self):
        if self.alive:
            self.rig.probe.publish(
                topics.JOINT_STATES,
                arrays_to_joint_state(
                    NAMES, self.q0, stamp_ns=self.rig.probe.node.get_clock().now().nanoseconds
                ),
            )

    def plan(self, P, settle=True, foreign=True):
        """
        (level, status values, trajectory arrays or None) of a request through P.

        With `settle` waits for its motion to end, then (`foreign`) commands the robot from
        elsewhere so the next plan starts from /joint_states.
        """
        self.stamp += 1
        stamp = self.stamp
        msg = PoseArray(
            poses=[Pose(position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))) for p in P]
        )
        msg.header.frame_id, msg.header.stamp = topics.BASE_FRAME, ns_to_time(stamp)
        self.rig.probe.publish(topics.PLAN_REQUEST, msg)
        mine = lambda box: [m for m in box if time_to_ns(m.header.stamp) == stamp]  # noqa: E731
        assert self.rig.probe.spin_until(lambda: mine(self.status), 20.0)
        status = mine(self.status)[0]
        values, level = status_values(status), status_level(status)
        traj = None
        if level == OK:
            assert self.rig.probe.spin_until(lambda: mine(self.traj), 5.0)
            traj = joint_trajectory_to_arrays(mine(self.traj)[0], NAMES, require=('positions',))
            if settle:
                self.rig.probe.spin_for(float(values['motion_duration_s']) + 0.1)
                if foreign:
                    self.rig.probe.publish(
                        topics.JOINT_COMMAND, arrays_to_joint_state(NAMES, self.q0, stamp_ns=7)
                    )
                    self.rig.probe.spin_for(0.05)
        return level, values, traj


def test_planner_node_live_parameters(rig):
    P = paper_circle(10)[:2]
    before = set(multiprocessing.active_children())
    planner = rig.start(PlannerNode)
    client = PlannerClient(rig, planner)
    child, = (p for p in multiprocessing.active_children() if p.name == 'planner_child'
              and p not in before)   # its planning child

    # require_obstacles: refused until an obstacle set arrives, or not
    level, values, _ = client.plan(P)
    assert level == ERROR and values['reason'] == 'no_obstacles'
    rig.set_ok(planner, require_obstacles=False)
    level, values, _ = client.plan(P)
    assert level == OK and values['start'] == 'joint_states'
    rig.set_ok(planner, require_obstacles=True)
    rig.start(ObstacleNode)
    assert rig.probe.spin_until(lambda: client.plan(P, settle=True)[0] == OK, 20.0)

    # speed_scale: the same plan, slower
    _, base, traj = client.plan(P)
    rig.set_ok(planner, speed_scale=0.5)
    _, slow, _ = client.plan(P)
    assert float(slow['motion_duration_s']) > 1.3 * float(base['motion_duration_s'])
    rig.set_ok(planner, speed_scale=1.0)

    # profile: the status says which time law ran
    assert 'profile' not in base
    rig.set_ok(planner, profile='smooth')
    _, smooth, _ = client.plan(P)
    assert smooth['profile'] in ('smooth', 'stop_at_via_points') and (
        'smooth_refused' in smooth
    ) == (smooth['profile'] != 'smooth')
    rig.set_ok(planner, profile='stop_at_via_points')

    # sample_dt: the published trajectory's spacing
    assert np.median(np.diff(traj.times)) == pytest.approx(0.01)
    rig.set_ok(planner, sample_dt=0.05)
    _, _, coarse = client.plan(P)
    assert np.median(np.diff(coarse.times)) == pytest.approx(0.05)

    # insertion: held at the given value through the via-points
    assert np.all(traj.positions[:, 0] == 0.0)
    rig.set_ok(planner, insertion=0.001)
    _, _, held = client.plan(P)
    assert held.positions[-1, 0] == pytest.approx(0.001)
    rig.set_ok(planner, insertion=-1.0)

    # n_h: IK candidates considered
    rig.set_ok(planner, n_h=2)
    _, few, _ = client.plan(P)
    assert int(few['candidates']) < int(base['candidates'])
    rig.set_ok(planner, n_h=12)

    # max_via_points
    rig.set_ok(planner, max_via_points=1)
    level, values, _ = client.plan(P)
    assert level == ERROR and values['reason'] == 'too_many_via_points'
    rig.set_ok(planner, max_via_points=1000)

    # margin: beyond the clearance the plan had, the same request keeps more or fails
    c1 = float(base['min_clearance_m'])
    assert c1 < 0.045, c1
    rig.set_ok(planner, margin=c1 + 0.005)
    level, values, _ = client.plan(P)
    assert level == ERROR or float(values['min_clearance_m']) >= c1 + 0.005
    rig.set_ok(planner, margin=float(MODEL.clearance_margin))

    # resume_tolerance: after our motion, the next starts from its last setpoint or /joint_states
    offset = np.array(
        [0.0, 0.01, 0.01, 0.01, 0.01, 0.01]
    )  # the robot still settling, 0.01 rad off
    _, _, end = client.plan(P, foreign=False)
    client.q0 = end.positions[-1] + offset
    rig.probe.spin_for(0.1)
    _, values, end = client.plan(P, foreign=False)
    assert values['start'] == 'last_setpoint'
    client.q0 = end.positions[-1] + offset
    rig.set_ok(planner, resume_tolerance=0.005)
    rig.probe.spin_for(0.1)
    _, values, _ = client.plan(P)
    assert values['start'] == 'joint_states'

    # plan_timeout: a stopped child is given up after it, the request refused, a new child
    # plans the next one
    rig.set_ok(planner, plan_timeout=1.0)
    os.kill(child.pid, signal.SIGSTOP)
    t0 = time.monotonic()
    level, values, _ = client.plan(P)
    assert level == ERROR and values['reason'] == 'planning_timeout'
    assert 1.0 <= time.monotonic() - t0 and float(values['plan_timeout_s']) == 1.0
    assert not child.is_alive()
    rig.set_ok(planner, plan_timeout=20.0)
    level, values, _ = client.plan(P)
    assert level == OK, values

    # joint_state_timeout: the same silence is stale or not
    rig.set_ok(planner, joint_state_timeout=60.0)
    client.alive = False
    rig.probe.spin_for(0.4)
    level, values, _ = client.plan(P, settle=False)
    assert level == OK
    rig.set_ok(planner, joint_state_timeout=0.1)
    rig.probe.spin_for(0.2)
    level, values, _ = client.plan(P, settle=False)
    assert level == ERROR and values['reason'] == 'stale_joint_states'


# ------------------------------------------------------------------ teleop_node


def test_teleop_node_speed_scale_and_status_period(rig):
    q0 = np.array([0.001, 0.3, 0.5, -0.4, 0.3, 0.2])
    node = rig.start(TeleopNode)
    probe = rig.probe
    statuses = probe.subscribe(topics.TELEOP_STATUS)
    assert probe.wait_for_subscribers(topics.JOINT_STATES) and probe.wait_for_subscribers(
        topics.TELEOP_CMD_VEL
    )
    probe.publish(topics.OBSTACLES, _empty_obstacles())
    probe.publish(topics.JOINT_STATES, arrays_to_joint_state(NAMES, q0, stamp_ns=1))
    probe.spin_for(0.2)

    def drive(seconds, speed=0.002):
        """cmd_vel along base x for `seconds`; the statuses it produced."""
        n = len(statuses)
        timer = probe.node.create_timer(
            0.02, lambda: probe.publish(topics.TELEOP_CMD_VEL, Twist(linear=_vec(speed)))
        )
        probe.spin_for(seconds)
        probe.node.destroy_timer(timer)
        probe.spin_for(0.3)  # it stops (timeout)
        return [status_values(s) for s in statuses[n:]]

    def peak(values):
        return max(float(v.get('tip_speed_mps', 0.0)) for v in values)

    slow = drive(1.0)
    assert peak(slow) == pytest.approx(0.002, rel=0.05)
    moving_reports = sum(v['reason'] == 'ok' for v in slow)
    rig.set_ok(node, speed_scale=3.0, status_period=0.05)
    fast = drive(1.0)
    assert peak(fast) == pytest.approx(0.006, rel=0.05)
    assert sum(v['reason'] == 'ok' for v in fast) >= max(
        2 * moving_reports, 8
    )  # 0.5 s -> 0.05 s period


def test_teleop_node_require_obstacles_holds_motion_until_a_set(rig):
    """Set live (no obstacle publisher anywhere): cmd_vel waits until an obstacle set comes."""
    q0 = np.array([0.001, 0.3, 0.5, -0.4, 0.3, 0.2])
    node = rig.start(TeleopNode)
    probe = rig.probe
    statuses = probe.subscribe(topics.TELEOP_STATUS)
    commands = probe.subscribe(topics.JOINT_COMMAND)
    assert probe.wait_for_subscribers(topics.JOINT_STATES) and probe.wait_for_subscribers(
        topics.TELEOP_CMD_VEL
    )
    probe.publish(topics.JOINT_STATES, arrays_to_joint_state(NAMES, q0, stamp_ns=1))
    probe.spin_for(0.2)
    rig.set_ok(node, require_obstacles=True)
    timer = probe.node.create_timer(
        0.02, lambda: probe.publish(topics.TELEOP_CMD_VEL, Twist(linear=_vec(0.002))))
    try:
        assert probe.spin_until(lambda: statuses, timeout=5.0)
        probe.spin_for(1.0)
        assert not commands, 'moved before any obstacle set'
        assert [status_values(s)['reason'] for s in statuses] == ['no_obstacles']
        probe.publish(topics.OBSTACLES, _empty_obstacles())   # a set (empty): it moves
        assert probe.spin_until(lambda: len(commands) >= 10, timeout=5.0)
    finally:
        probe.node.destroy_timer(timer)


def test_teleop_node_joint_state_timeout_brakes_to_rest_and_refuses_until_states_return(rig):
    """
    /joint_states fall silent mid-motion: with the timeout set, the tip brakes to rest.

    One ERROR 'stale_joint_states', the setpoints come to rest within the limits (checked
    from the setpoints), later commands are refused with that reason, and a state arriving
    again lets the next command move. Without it (0, the default) the other teleop tests
    here drive on a single state.
    """
    q0 = np.array([0.001, 0.3, 0.5, -0.4, 0.3, 0.2])
    node = rig.start(TeleopNode)
    probe = rig.probe
    statuses = probe.subscribe(topics.TELEOP_STATUS, depth=1000)
    commands = probe.subscribe(topics.JOINT_COMMAND, depth=1000)
    assert probe.wait_for_subscribers(topics.JOINT_STATES) and probe.wait_for_subscribers(
        topics.TELEOP_CMD_VEL)
    probe.publish(topics.OBSTACLES, _empty_obstacles())
    rig.set_ok(node, joint_state_timeout=0.4)
    state = probe.node.create_timer(0.01, lambda: probe.publish(
        topics.JOINT_STATES, arrays_to_joint_state(NAMES, q0, stamp_ns=1)))
    drive = probe.node.create_timer(
        0.02, lambda: probe.publish(topics.TELEOP_CMD_VEL, Twist(linear=_vec(0.01))))
    try:
        assert probe.spin_until(lambda: len(commands) >= 30, timeout=10.0)
        probe.node.destroy_timer(state)          # the robot falls silent mid-motion
        n = len(statuses)

        def reasons():
            return [(status_level(s), status_values(s)['reason']) for s in statuses[n:]]

        assert probe.spin_until(lambda: (ERROR, 'stale_joint_states') in reasons(), 5.0)
        probe.spin_for(1.0)
        # one ERROR for the silence, then one per refused command: all name it
        got = reasons()
        assert {r for lv, r in got if lv == ERROR} == {'stale_joint_states'}
        first = got.index((ERROR, 'stale_joint_states'))
        assert {r for _, r in got[first:]} <= {'stale_joint_states', 'idle'}, got
        qs = np.array([joint_state_to_arrays(c, NAMES).position for c in commands])
        qd = np.array([joint_state_to_arrays(c, NAMES).velocity for c in commands])
        t = np.array([time_to_ns(c.header.stamp) for c in commands]) * 1e-9
        assert not np.any(qd[-1]), 'the last setpoint is at rest'
        v = np.diff(qs, axis=0) / np.diff(t)[:, None]
        assert np.all(np.abs(v) <= MODEL.velocity_limit * (1 + 1e-6) + 1e-9)
        a = np.diff(v, axis=0) / np.diff(t)[1:, None]
        assert np.all(np.abs(a) <= MODEL.acceleration_limit * 1.001 + 1e-6)
        stopped = len(commands)
        probe.spin_for(0.5)
        assert len(commands) == stopped, 'setpoints while the robot is silent'
        # raised live over the silence, commands are taken again: a target 20 mm on
        probe.node.destroy_timer(drive)
        rig.set_ok(node, joint_state_timeout=60.0)
        goal = tip_position(MODEL, qs[-1]) + [0.02, 0.0, 0.0]
        probe.publish(topics.TELEOP_TARGET, array_to_point_stamped(goal, 3, topics.BASE_FRAME))
        assert probe.spin_until(lambda: len(commands) > stopped + 10, timeout=5.0)
        # lowered again mid-motion: the same silence is stale, the target motion brakes
        n = len(statuses)
        rig.set_ok(node, joint_state_timeout=0.4)
        assert probe.spin_until(lambda: (ERROR, 'stale_joint_states') in reasons(), 5.0)
        probe.spin_for(1.0)
        stopped = len(commands)
        probe.spin_for(0.5)
        assert len(commands) == stopped, 'the target motion went on in the silence'
        last = joint_state_to_arrays(commands[-1], NAMES)
        assert not np.any(last.velocity)
        assert np.linalg.norm(tip_position(MODEL, last.position) - goal) > 1e-3
        probe.publish(topics.JOINT_STATES, arrays_to_joint_state(NAMES, last.position, stamp_ns=2))
        drive = probe.node.create_timer(
            0.02, lambda: probe.publish(topics.TELEOP_CMD_VEL, Twist(linear=_vec(0.01))))
        assert probe.spin_until(lambda: len(commands) > stopped + 5, timeout=5.0)
    finally:
        probe.node.destroy_timer(drive)


def _vec(x):
    from geometry_msgs.msg import Vector3

    return Vector3(x=float(x), y=0.0, z=0.0)


def _empty_obstacles():
    from visualization_msgs.msg import Marker, MarkerArray

    m = Marker(action=Marker.DELETEALL)
    m.header.frame_id = topics.BASE_FRAME
    return MarkerArray(markers=[m])


def test_the_table_generator_builds_exactly_these_nodes():
    assert {exe for exe, _ in node_classes()} >= set(EFFECTS) | {
        'description_node',
        'recorder',
        'replayer',
    }
    assert construction_overrides('ik_node', None) == []
