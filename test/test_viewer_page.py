"""
The viewer node with a real browser and the stack's installed nodes as processes.

The viewer node with a real browser (Debian's chromium, headless) and the stack's installed nodes
as their own processes.

Oracles the viewer does not share: FK by the description's DH code (not the URDF parser
the viewer uses), the URDF as description_node publishes it, the obstacles as
obstacle_node publishes them, screenshots rendered by Chromium, teleop_node's own motion.

matplotlib and the viewer node (viser) are imported where they are used: collection imports
this module in every pytest-xdist worker, and only one of them runs it (1.5 CPU s saved in
each of the others).
"""
from __future__ import annotations

import os
from pathlib import Path
import re
import socket

import numpy as np
import pytest
from rclpy.parameter import Parameter
from snake_description import default_model
from snake_description.kinematics import frame_poses, tip_position
from snake_description.urdf import link_name
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import status_values
from snake_msgs_bridge.geometry import point_to_array
from snake_msgs_bridge.joint_state import arrays_to_joint_state, joint_state_to_arrays
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.testing.isolation import NodeProcess
from snake_msgs_bridge.testing.probe import Probe
from snake_viewer import browser
from visualization_msgs.msg import Marker

pytestmark = pytest.mark.system
CHROMIUM = browser.chromium()
ARTEFACTS = Path(os.environ.get('SNAKE_VIEWER_ARTEFACTS',
                                '')) if os.environ.get('SNAKE_VIEWER_ARTEFACTS') else None
WIDTH, HEIGHT = 1280, 800


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def screenshot(url: str, out: Path) -> np.ndarray:
    """Headless Chromium's screenshot of the page (RGB floats in [0, 1], HEIGHT x WIDTH)."""
    import matplotlib.image as mpimg   # where used (the module's docstring says why)
    browser.screenshot_virtual(url, out, WIDTH, HEIGHT)
    return mpimg.imread(out)[..., :3]


def robot_coloured(rgb: np.ndarray) -> np.ndarray:
    """
    Pixels of the URDF's grey-lavender (0.6, 0.6, 0.65) as lit.

    Red = green, blue a little above, darker than the white floor (grid lines and shadows are
    neutral grey, the trace and gizmo saturated).
    """
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return (np.abs(r - g) < 0.03) & (b - r > 0.015) & (b - r < 0.12) & (rgb.mean(axis=-1) < 0.9) \
        & (rgb.mean(axis=-1) > 0.2)


def project(points: np.ndarray, eye: np.ndarray, look_at: np.ndarray,
            fov_rad: float) -> np.ndarray:
    """Pixel (u, v) of world points for a perspective camera (up = +z), as three.js draws."""
    f = look_at - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    rel = points - eye
    x, y, z = rel @ r, rel @ u, rel @ f
    t = np.tan(fov_rad / 2.0)
    px = (x / (z * t * WIDTH / HEIGHT) + 1.0) / 2.0 * WIDTH
    py = (1.0 - y / (z * t)) / 2.0 * HEIGHT
    return np.column_stack([px, py])


def world_link_poses(model, q) -> dict[str, np.ndarray]:
    """Every DH frame's pose in `world` by the description's DH FK and the mount."""
    W = np.eye(4)
    W[:3, :3] = model.world_R_base
    W[:3, 3] = model.mount_xyz
    poses = frame_poses(model, np.asarray(q, dtype=float))
    out = {'base_link': W}
    for i in range(1, model.n_joints + 1):
        out[link_name(i)] = W @ poses[i]
    return out


def n_added(array) -> int:
    return sum(m.action == Marker.ADD for m in array.markers)


def scene_names(app) -> set[str]:
    """Names of the scene nodes the viser server holds (what it sends every page)."""
    return set(app.server.scene._handle_from_node_name)


@pytest.fixture(scope='module')
def stack_processes(tmp_path_factory):
    """
    description_node and obstacle_node as processes, shared by this module's tests.

    Both only publish latched topics; the one test that changes the obstacle set restores it.
    Each must exit 0 at the module's end (a clean SIGINT shutdown).
    """
    logs = tmp_path_factory.mktemp('viewer_stack')
    procs = [NodeProcess(package, executable, logs / f'{executable}.log')
             for package, executable in (('snake_description', 'description_node'),
                                         ('snake_planner', 'obstacle_node'))]
    yield procs
    failures = []
    for proc in procs:
        was_alive = proc.alive()
        code = proc.stop()
        if not was_alive or code != 0:
            failures.append(f'{proc.name} exited {code}:\n{proc.output()[-2000:]}')
    assert not failures, '\n'.join(failures)


@pytest.fixture
def viewer_stack(stack_processes):
    """
    Start a fresh viewer node for each test, in this process, on the shared stack.

    In this process so its scene can be read; all on the session's private domain.
    """
    dead = [p.name for p in stack_processes if not p.alive()]
    assert not dead, f'died during an earlier test: {dead}'
    with Probe('viewer_test_probe') as probe:
        port = Parameter('port', value=free_port())
        from snake_viewer.viewer_node import ViewerNode   # where used, as matplotlib
        node = ViewerNode(context=probe.context, parameter_overrides=[port])
        probe.add_node(node)
        obstacles = probe.subscribe(topics.OBSTACLES)
        descriptions = probe.subscribe(topics.ROBOT_DESCRIPTION)
        assert probe.spin_until(lambda: node.app.robot is not None and obstacles and descriptions
                                and len(node.app.obstacle_specs) == n_added(obstacles[-1]), 30.0)
        try:
            yield probe, node
        finally:
            probe.executor.remove_node(node)
            node.destroy_node()


@pytest.mark.skipif(CHROMIUM is None, reason='needs Debian chromium (./snake setup installs it)')
def test_page_shows_robot_and_obstacles_posed_by_joint_states(viewer_stack, tmp_path):
    probe, node = viewer_stack
    model = default_model()
    app = node.app
    rng = np.random.default_rng(13)
    configs = [np.zeros(model.n_joints), np.asarray(model.upper, dtype=float),
               np.asarray(model.lower, dtype=float)]
    configs += [rng.uniform(model.lower, model.upper) for _ in range(5)]
    for k, q in enumerate(configs):
        before = app.frames.shown
        probe.publish(topics.JOINT_STATES, arrays_to_joint_state(model.joint_names, q,
                                                                 stamp_ns=1_000_000 + k))
        assert probe.spin_until(lambda: app.frames.shown > before, 10.0)
        shown = app.link_poses()
        for link, T in world_link_poses(model, q).items():
            assert np.abs(shown[link][:3, 3] - T[:3, 3]).max() <= 1e-9, (k, link)
            assert np.abs(shown[link][:3, :3] - T[:3, :3]).max() <= 1e-9, (k, link)
    # the scene tree: every URDF link (as description_node publishes it) and every obstacle
    names = scene_names(app)
    urdf_links = set(re.findall(r'<link name="([^"]+)"',
                                probe.received[topics.ROBOT_DESCRIPTION.name][-1].data))
    assert {f'/world/robot/{link}' for link in urdf_links} <= names
    for m in [m for m in probe.received[topics.OBSTACLES.name][-1].markers
              if m.action == Marker.ADD]:
        assert {f'/world/obstacles/{m.ns}_{m.id}',
                f'/world/obstacles/{m.ns}_{m.id}_margin'} <= names, m.ns

    # a pose that spreads the robot out, then the page as Chromium renders it
    q = np.array([0.001, 0.4, 0.6, -0.5, 0.5, 0.3])
    probe.publish(topics.JOINT_STATES, arrays_to_joint_state(model.joint_names, q,
                                                             stamp_ns=2_000_000))
    probe.spin_until(lambda: np.allclose(app.joint_positions['bend_1'], 0.6), 5.0)
    app.refresh()
    out = (ARTEFACTS or tmp_path) / 'viewer.png'
    out.parent.mkdir(parents=True, exist_ok=True)
    pts = np.array([T[:3, 3] for T in world_link_poses(model, q).values()])
    px = project(pts, app.framing.position, app.framing.look_at, np.deg2rad(75.0))
    lo, hi = np.floor(px.min(axis=0)).astype(int) - 5, np.ceil(px.max(axis=0)).astype(int) + 5
    assert (lo >= 0).all() and (hi[0] < WIDTH - 330) and hi[1] < HEIGHT, \
        f'robot off screen: {lo} {hi}'
    # up to three renders: once, on the loaded machine, the page was shot while the whole
    # scene was still faded in (every object at a few % contrast); the checks are the same
    for _ in range(3):
        image = screenshot(f'http://127.0.0.1:{app.port}/', out)
        assert image.shape[:2] == (HEIGHT, WIDTH)
        region = image[lo[1]:hi[1], lo[0]:hi[0]]
        robot_px = robot_coloured(region).sum()
        if robot_px > 300:
            break
    outside = image[:, :WIDTH - 330].copy()
    outside[lo[1]:hi[1], lo[0]:hi[0]] = 1.0
    outside[:160, :320] = 1.0    # viser's 'software WebGL' notice (grey text on white)
    stray = robot_coloured(outside).sum()
    assert robot_px > 300, \
        f'only {robot_px} robot-coloured pixels in the robot region {lo}..{hi} ({out})'
    assert robot_px > stray, (robot_px, stray)


def test_target_handle_streams_the_teleop_target_teleop_node_follows(viewer_stack, start_node):
    probe, node = viewer_stack
    model = default_model()
    start_node('snake_dynamics', 'robot_node')
    start_node('snake_planner', 'teleop_node')
    states = probe.subscribe(topics.JOINT_STATES)
    teleop = probe.subscribe(topics.TELEOP_STATUS)
    targets = probe.subscribe(topics.TELEOP_TARGET)
    # teleop_node and the probe both hear the viewer's target publisher
    assert probe.spin_until(lambda: node.target_publisher.get_subscription_count() >= 2, 20.0)
    assert probe.spin_until(lambda: len(states) > 5 and node.app.frames.shown > 0, 20.0)
    q0 = joint_state_to_arrays(states[-1], model.joint_names).position
    tip0 = tip_position(model, q0)
    goal = tip_position(model, q0 + np.array([0.0005, 0.05, 0.06, -0.04, 0.05,
                                              0.03]))  # reachable, cm away
    assert 1e-3 < np.linalg.norm(goal - tip0) < 5e-2
    node.app.drag_target(goal)
    assert probe.spin_until(lambda: targets, 5.0)
    assert np.abs(point_to_array(targets[-1].point) - goal).max() <= 1e-12
    assert targets[-1].header.frame_id == topics.BASE_FRAME
    sent = time_to_ns(targets[-1].header.stamp)

    def tip_now():
        return tip_position(model, joint_state_to_arrays(states[-1], model.joint_names).position)

    assert probe.spin_until(lambda: np.linalg.norm(tip_now() - goal) < 2e-4, 20.0), \
        f'teleop_node did not bring the tip to the handle: ' \
        f'{np.linalg.norm(tip_now() - goal)} m off; ' \
        f'teleop status: {[(s.status[0].message, status_values(s)) for s in teleop[-3:]]}'
    assert time_to_ns(states[-1].header.stamp) > 0 and sent > 0
    # stop: a zero twist on the stack's cmd_vel topic
    twists = probe.subscribe(topics.TELEOP_CMD_VEL)
    node.app.stop()
    assert probe.spin_until(lambda: twists, 5.0)
    t = twists[-1]
    assert (t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y,
            t.angular.z) == (0.0,) * 6


def test_plan_and_obstacle_buttons_publish_on_the_stack_topics(viewer_stack):
    probe, node = viewer_stack
    app = node.app
    plans = probe.subscribe(topics.PLAN_REQUEST)
    updates = probe.subscribe(topics.OBSTACLES_UPDATE)
    assert app.request_plan() is None and not plans          # no via-points: nothing sent
    for p in ([0.05, 0.1, 0.02], [0.04, 0.11, 0.0]):
        app.drag_target(p)
        app.add_via_point()
    assert app.request_plan() is not None
    assert probe.spin_until(lambda: plans, 5.0)
    got = np.array([point_to_array(p.position) for p in plans[-1].poses])
    assert np.abs(got - [[0.05, 0.1, 0.02], [0.04, 0.11, 0.0]]).max() <= 1e-12
    # add an obstacle at the handle: obstacle_node takes it and republishes the full set
    n_before = len(app.obstacle_specs)
    spec = app.add_obstacle_at_handle()
    assert probe.spin_until(lambda: len(app.obstacle_specs) == n_before + 1, 10.0)
    assert probe.spin_until(lambda: updates, 5.0)
    key = f'{spec.ns}/{spec.id}'
    app.drag_target([0.03, 0.12, 0.01])
    app.move_obstacle_to_handle(key)
    assert probe.spin_until(lambda: np.allclose(app.obstacle_specs[(spec.ns, spec.id)].pose[:3, 3],
                                                [0.03, 0.12, 0.01], atol=1e-12), 10.0)
    app.delete_obstacle(key)
    assert probe.spin_until(lambda: len(app.obstacle_specs) == n_before, 10.0)
    assert f'/world/obstacles/{spec.ns}_{spec.id}' not in scene_names(app)


def test_clearance_margin_is_live_and_checked(viewer_stack):
    probe, node = viewer_stack
    assert any(n.endswith('_margin') for n in scene_names(node.app))
    refused = node.set_parameters([Parameter('clearance_margin', value=-0.001)])[0]
    assert not refused.successful and refused.reason
    assert node.set_parameters([Parameter('clearance_margin', value=0.0)])[0].successful
    assert not any(n.endswith('_margin') for n in scene_names(node.app))
    assert node.set_parameters([Parameter('clearance_margin', value=0.004)])[0].successful
    shells = [n for n in scene_names(node.app) if n.endswith('_margin')]
    assert len(shells) == len(node.app.obstacle_specs)
    read_only = node.set_parameters([Parameter('port', value=1234)])[0]
    assert not read_only.successful
