"""
Regressions of issue 12's review, in process, checked apart from the teleop core.

Regressions of issue 12's review, in process, checked apart from the teleop core: tips by pinocchio
FK, limits by finite differences and clearance by coal on markers built here straight from the
scene YAML (testkit/safety_oracle.py), not through snake_planner's obstacles.

1. From q = 0 in the default scene (the launch file's and the demo's) the paper circle's
   centre is reached within 1 mm in under distance / cap + 2 s, on the straight line, and
   the status never says the tip is stalled, singular or detouring.
2. A goal the tip cannot approach is given up with its reason, and that reason stays (the
   status never turns to idle or ok) until the next command.
3. A Twist whose line runs on past the end of the start pose's IK family member (a joint
   limit) goes on along the line instead of stopping there.
"""
import math
from pathlib import Path

from geometry_msgs.msg import Point
import numpy as np
import pytest
from snake_description import default_model
from snake_kinematics import solve, UnreachableError
from snake_planner.obstacles import load_scene, Obstacle
from snake_planner.teleop import IDLE, OK, PLANNING, TeleopConfig, TeleopCore, UNREACHABLE
from testkit.safety_oracle import SafetyChecker, solids_from_markers
from visualization_msgs.msg import Marker
import yaml

MODEL = default_model()
CAP = 0.02
CENTRE = np.array([0.19, 0.02, 0.13])
SCENE = Path(__file__).resolve().parent.parent / 'snake_planner' / 'config' / 'scenes' / \
    'default.yaml'
PERIOD = 10_000_000


@pytest.fixture(scope='module')
def checker():
    return SafetyChecker(MODEL)


def _quaternion(roll, pitch, yaw):
    """(x, y, z, w) of R = Rz(yaw) Ry(pitch) Rx(roll), the URDF convention."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def scene_markers(path):
    """Markers (RViz conventions) of a scene YAML, read here with yaml alone."""
    out = []
    for doc in yaml.safe_load(Path(path).read_text())['obstacles']:
        kind = {'sphere': Marker.SPHERE, 'box': Marker.CUBE, 'cylinder': Marker.CYLINDER,
                'mesh': Marker.TRIANGLE_LIST}[doc['type']]
        m = Marker(type=kind, action=Marker.ADD, ns='scene', id=int(doc['id']))
        m.header.frame_id = 'base_link'
        m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in doc['xyz'])
        q = _quaternion(*doc.get('rpy', (0.0, 0.0, 0.0)))
        m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, \
            m.pose.orientation.w = q
        if kind == Marker.SPHERE:
            m.scale.x = m.scale.y = m.scale.z = 2.0 * doc['radius']
        elif kind == Marker.CUBE:
            m.scale.x, m.scale.y, m.scale.z = (float(v) for v in doc['size'])
        elif kind == Marker.CYLINDER:
            m.scale.x = m.scale.y = 2.0 * doc['radius']
            m.scale.z = float(doc['length'])
        else:
            m.scale.x = m.scale.y = m.scale.z = 1.0
            v = doc['vertices']
            m.points = [Point(x=float(v[i][0]), y=float(v[i][1]), z=float(v[i][2]))
                        for f in doc['faces'] for i in f]
        out.append(m)
    return out


def run(core, cycles, each=None):
    steps = []
    for k in range(1, cycles + 1):
        if each is not None:
            each(core, k * PERIOD)
        steps += core.step(k * PERIOD)
        if core.idle and k > 2 and each is None:
            break
    return steps


def check_line(checker, steps, q0, u, solids=()):
    """
    Check a run with the oracle and against the line through its start tip.

    Oracle report, worst tip speed / cap and the worst distance (m) from the line through the
    start tip along u.
    """
    Q = np.array([q0] + [s.q for s in steps])
    t = np.array([steps[0].t_ns - PERIOD] + [s.t_ns for s in steps]) * 1e-9
    report = checker.check(t, Q, list(solids))
    tips = checker.frame_origins(Q)[:, -1]
    speed = np.linalg.norm(np.diff(tips, axis=0), axis=1) / np.diff(t)
    d = tips - tips[0]
    dev = np.linalg.norm(d - np.outer(d @ u, u), axis=1)
    return report, float(speed.max()) / CAP, float(dev.max()), tips


def test_circle_centre_from_q0_in_the_default_scene(checker):
    solids = solids_from_markers(scene_markers(SCENE))
    core = TeleopCore(MODEL, TeleopConfig.for_model(MODEL))
    core.set_joint_state(np.zeros(6))
    core.set_obstacles(load_scene(SCENE))
    core.command_target(CENTRE, 0)
    steps = run(core, 1500)
    start = checker.frame_origins(np.zeros(6))[0, -1]
    distance = float(np.linalg.norm(CENTRE - start))
    report, speed, dev, tips = check_line(checker, steps, np.zeros(6),
                                          (CENTRE - start) / distance, solids)
    assert report.ok, report.violations[:5]
    assert report.min_clearance >= checker.margin
    assert speed <= 1.01 and dev <= 5e-4, (speed, dev)
    reached = np.nonzero(np.linalg.norm(tips - CENTRE, axis=1) < 1e-3)[0]
    assert reached.size, np.linalg.norm(tips[-1] - CENTRE)
    assert reached[0] * PERIOD * 1e-9 < distance / CAP + 2.0
    assert core.idle and core.step((len(steps) + 5) * PERIOD) == [] and core.reason == IDLE
    assert not {'stalled', 'singular', 'joint_space'} & {s.reason for s in steps}


def test_a_goal_given_up_keeps_its_reason_until_the_next_command():
    goal = np.array([0.19, 0.02, 0.13])
    pose = np.eye(4)
    pose[:3, 3] = goal                          # the goal inside an obstacle: no clear member
    core = TeleopCore(MODEL, TeleopConfig.for_model(MODEL))
    core.set_joint_state(np.zeros(6))
    core.set_obstacles([Obstacle(1, 'sphere', pose, dims=[0.01])])
    core.command_target(goal, 0)
    steps = run(core, 3000)
    assert core.idle
    reason = core.reason
    assert reason not in (OK, IDLE), reason
    tip = checker_tip(core.q)
    assert np.linalg.norm(tip - goal) > 1e-3   # it did not arrive
    for k in range(50):                        # idle from here: the reason stays
        assert core.step((len(steps) + 10 + k) * PERIOD) == []
        assert core.reason == reason
    t = (len(steps) + 100) * PERIOD
    core.command_velocity(np.array([0.0, 0.0, -0.01]), t)    # a new command: a new reason
    core.step(t)
    core.step(t + PERIOD)
    assert core.reason != reason


def checker_tip(q):
    return SafetyChecker(MODEL).frame_origins(q)[0, -1]


def _twist_cases():
    """
    Return Twist cases whose line runs on past a family member's end.

    Start poses and directions (base_link) whose line runs on past the end of the start pose's
    IK family member (the previous core stopped there with 'joint_limits').
    """
    rng = np.random.default_rng(3)
    out = []
    for i in range(17):
        q0 = rng.uniform(MODEL.lower, MODEL.upper)
        d = rng.normal(size=3)
        if i in (2, 5, 16):
            out.append((q0, d / np.linalg.norm(d)))
    return out


@pytest.mark.parametrize('case', range(3))
def test_twist_goes_on_along_the_line_past_a_member_end(checker, case):
    q0, u = _twist_cases()[case]
    core = TeleopCore(MODEL, TeleopConfig.for_model(MODEL))
    core.set_joint_state(q0)
    steps = run(core, 400, lambda c, t: c.command_velocity(u * CAP, t))
    report, speed, dev, tips = check_line(checker, steps, q0, u)
    assert report.ok, report.violations[:5]
    assert speed <= 1.01 and dev <= 5e-4, (speed, dev)
    # the line stays reachable (an exact IK exists) for this long from the start tip
    reachable = 0.0
    for s in np.arange(5e-4, 0.08, 5e-4):
        try:
            solve(MODEL, tips[0] + s * u)
        except UnreachableError:
            break
        reachable = s
    progress = float((tips[-1] - tips[0]) @ u)
    assert progress >= min(reachable, 0.06), (
        progress, reachable, {s.reason for s in steps})


# --- the status review (teleop status defects) ------------------------------------------------

def test_a_motion_from_rest_never_says_idle():
    """The first setpoint of a command (a target's guide planned, a Twist) says 'planning'."""
    core = TeleopCore(MODEL, TeleopConfig.for_model(MODEL))
    core.set_joint_state(np.zeros(6))
    core.set_obstacles(load_scene(SCENE))
    core.command_target(CENTRE, 0)
    steps = run(core, 30, lambda c, t: None)
    assert steps and steps[0].reason == PLANNING
    assert IDLE not in {s.reason for s in steps}
    core = TeleopCore(MODEL, TeleopConfig.for_model(MODEL))
    core.set_joint_state(np.zeros(6))
    steps = run(core, 30, lambda c, t: c.command_velocity(np.array([0.0, 0.0, -CAP]), t))
    assert steps and steps[0].reason == PLANNING
    assert IDLE not in {s.reason for s in steps}
    assert core.reason != IDLE


def test_an_unreachable_goal_stops_short_with_its_reason(checker):
    goal = np.array([0.5, 0.0, 0.1])
    core = TeleopCore(MODEL, TeleopConfig.for_model(MODEL))
    core.set_joint_state(np.zeros(6))
    core.set_obstacles(load_scene(SCENE))
    core.command_target(goal, 0)
    steps = run(core, 4000)
    assert core.idle
    tip = checker.frame_origins(core.q)[0, -1]
    assert np.linalg.norm(tip - goal) > 0.1              # out of reach: stopped short
    assert IDLE not in {s.reason for s in steps}
    assert steps[-1].reason == UNREACHABLE and core.reason == UNREACHABLE
    assert core.gave_up == UNREACHABLE
    for k in range(50):                                  # idle from here: the reason stays
        assert core.step((len(steps) + 10 + k) * PERIOD) == []
        assert core.reason == UNREACHABLE
    t = (len(steps) + 100) * PERIOD
    core.command_velocity(np.array([0.0, 0.0, -0.01]), t)    # a new command: a new reason
    core.step(t)
    core.step(t + PERIOD)
    assert core.reason != UNREACHABLE and core.gave_up is None
