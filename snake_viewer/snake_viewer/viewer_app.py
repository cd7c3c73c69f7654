"""
The operator page (viser), without rclpy.

What it shows and what the operator's controls send, as plain values. viewer_node feeds it from the
topics and hands its outputs to publishers; tests drive it directly.

Scene tree (names under `/world`, every pose in metres in the URDF root frame; the
camera is set so the robot fills the view, with a near plane fitted to its size):
- `/world/robot/<link>`: one frame per URDF link, posed by the latest joint state, with
  its visuals as children (`.../visual_<k>`);
- `/world/obstacles/<ns>_<id>` and `.../margin`: each obstacle and its clearance shell;
- `/world/plan/path`, `/world/plan/via_<k>`: the planned tip path and its via-points;
  `/world/trace`: the executed tip trace; `/world/ik/<k>`: IK targets and reached points;
- `/world/target`: the draggable handle that streams teleop targets.
Thread safety: viser runs callbacks in its own threads; every entry point takes a lock.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
import socket
import threading
import time
from typing import Callable

import numpy as np
from snake_msgs_bridge.geometry import matrix_to_quaternion
from snake_msgs_bridge.markers import ADD, BOX, CYLINDER, DELETE, MarkerSpec, MESH, SPHERE
from snake_msgs_bridge.urdf_kinematics import parse_urdf, UrdfRobot
import viser

from .scene_shapes import frame_robot, margin_shell, marker_solid, Solid, tip_link, tip_path

LEVEL_NAMES = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}
LEVEL_COLOURS = {0: (40, 170, 60), 1: (230, 160, 0), 2: (220, 40, 40), 3: (120, 120, 120)}


def wxyz(T: np.ndarray) -> np.ndarray:
    """Return viser's (w, x, y, z) quaternion of a 4x4 transform's rotation."""
    x, y, z, w = matrix_to_quaternion(T[:3, :3])
    return np.array([w, x, y, z])


def rgb(rgba) -> tuple[int, int, int]:
    return tuple(int(round(255 * float(c))) for c in rgba[:3])


@dataclass
class Outputs:
    """
    What the page's controls send (set by viewer_node; each gets plain values, m).

    target(p (3,)): a teleop target in the robot's base frame; plan(points (N, 3)): a plan
    request through via-points; stop(): a zero twist; obstacles(specs): an obstacle update
    (ADD/DELETE specs in the base frame).
    """

    target: Callable[[np.ndarray], None] = lambda p: None
    plan: Callable[[np.ndarray], None] = lambda pts: None
    stop: Callable[[], None] = lambda: None
    obstacles: Callable[[list], None] = lambda specs: None


@dataclass
class FrameCounter:
    """Joint states shown: count and the monotonic times of the last ones (for a rate)."""

    shown: int = 0
    times: deque = field(default_factory=lambda: deque(maxlen=1000))

    def tick(self) -> None:
        self.shown += 1
        self.times.append(time.monotonic())

    def rate(self, window_s: float = 2.0) -> float:
        """Joint states shown per second over the last window_s."""
        now = time.monotonic()
        recent = [t for t in self.times if now - t <= window_s]
        if len(recent) < 2:
            return 0.0
        return (len(recent) - 1) / max(recent[-1] - recent[0], 1e-9)


def check_host(host: str) -> None:
    """
    Raise OSError unless this machine can serve on `host` (an address of its own).

    viser's server thread, failing to bind an address that is not the machine's (192.0.2.1)
    or no address at all (999.1.1.1), left ViserServer() waiting for ever, deaf to SIGINT and
    SIGTERM. A bind to an ephemeral port of `host` tells first (a taken port is viser's to
    handle: it moves on to the next one).
    """
    try:
        infos = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as e:
        raise OSError(f'host {host!r} is no address: {e}') from None
    family, kind, proto, _, address = infos[0]
    with socket.socket(family, kind, proto) as probe:
        probe.bind(address)


class ViewerApp:
    """
    The viser server and its scene.

    `base_frame` names the URDF link in which obstacles (marker frames), IK targets and teleop
    targets are given; `margin` is the clearance margin (m) drawn around obstacles; `trace_length`
    the executed tip points kept.
    """

    def __init__(self, host: str = '127.0.0.1', port: int = 8080, base_frame: str = 'base_link',
                 margin: float = 0.002, trace_length: int = 2000, outputs: Outputs | None = None):
        check_host(host)
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.port = self.server.get_port()
        self.base_frame = base_frame
        self.margin = margin
        self.out = outputs or Outputs()
        self.frames = FrameCounter()
        self._lock = threading.RLock()
        self.robot: UrdfRobot | None = None
        self.tip = ''
        self.joint_positions: dict[str, float] = {}
        self.link_handles: dict[str, viser.FrameHandle] = {}
        self.obstacle_specs: dict[tuple[str, int], MarkerSpec] = {}
        self._obstacle_handles: dict[tuple[str, int], list] = {}
        self._trace: deque = deque(maxlen=trace_length)
        self._trace_handle = None
        self._plan_handles: list = []
        self._ik_handles: dict[int, list] = {}
        self._ik_targets: dict[int, np.ndarray] = {}
        self.via_points: list[np.ndarray] = []
        self.statuses: dict[str, tuple[int, str, dict]] = {}
        self.framing = None
        self.errors: list[str] = []
        self.server.scene.set_up_direction('+z')
        self.root = self.server.scene.add_frame('/world', show_axes=False)
        self.grid = None
        self.target = self.server.scene.add_transform_controls(
            '/world/target', scale=0.05, disable_rotations=True, depth_test=False)
        self.server.scene.add_icosphere('/world/target/ball', radius=0.0015, color=(30, 120, 255))
        self.target.on_update(lambda event: self._on_target_drag())
        self._build_gui()
        self.server.on_client_connect(lambda client: self._frame_client(client))

    # --- GUI -----------------------------------------------------------------------------

    def _build_gui(self) -> None:
        gui = self.server.gui
        with gui.add_folder('Operator'):
            self.stop_button = gui.add_button('STOP (zero twist)', color='red')
            self.stop_button.on_click(lambda _: self.stop())
            self.stream_box = gui.add_checkbox('Stream handle as teleop target',
                                               initial_value=True)
            self.via_button = gui.add_button('Add via-point at handle')
            self.via_button.on_click(lambda _: self.add_via_point())
            self.plan_button = gui.add_button('Plan through via-points')
            self.plan_button.on_click(lambda _: self.request_plan())
            self.clear_button = gui.add_button('Clear via-points')
            self.clear_button.on_click(lambda _: self.clear_via_points())
            self.reset_button = gui.add_button('Reset camera')
            self.reset_button.on_click(lambda _: self.reset_camera())
        with gui.add_folder('Obstacles'):
            self.obstacle_kind = gui.add_dropdown('Shape', (SPHERE, BOX, CYLINDER),
                                                  initial_value=SPHERE)
            self.obstacle_size = gui.add_number('Size (mm)', initial_value=6.0, min=0.1,
                                                max=500.0, step=0.1)
            self.obstacle_add = gui.add_button('Add at handle')
            self.obstacle_add.on_click(lambda _: self.add_obstacle_at_handle())
            self.obstacle_pick = gui.add_dropdown('Obstacle', ('-',), initial_value='-')
            self.obstacle_move = gui.add_button('Move to handle')
            self.obstacle_move.on_click(
                lambda _: self.move_obstacle_to_handle(self.obstacle_pick.value))
            self.obstacle_delete = gui.add_button('Delete')
            self.obstacle_delete.on_click(lambda _: self.delete_obstacle(self.obstacle_pick.value))
        with gui.add_folder('Status'):
            self.status_md = gui.add_markdown('waiting for the robot description ...')
            self.joints_md = gui.add_markdown('')

    # --- camera ---------------------------------------------------------------------------

    def _frame_client(self, client) -> None:
        with self._lock:
            framing = self.framing
        if framing is None:
            return
        try:
            client.camera.up_direction = (0.0, 0.0, 1.0)
            client.camera.position = framing.position
            client.camera.look_at = framing.look_at
            client.camera.near = framing.near
            client.camera.far = framing.far
        except Exception as e:  # noqa: BLE001 - a page that left meanwhile
            self.errors.append(f'camera of client {client.client_id}: {e!r}')

    def reset_camera(self) -> None:
        """Every connected page back to the start framing."""
        for client in self.server.get_clients().values():
            self._frame_client(client)

    # --- robot ----------------------------------------------------------------------------

    def set_robot(self, urdf_text: str) -> None:
        """Build the robot from a URDF (raises UrdfError) and frame the view on it."""
        robot = parse_urdf(urdf_text)
        with self._lock:
            for h in self.link_handles.values():
                h.remove()
            self.robot, self.tip = robot, tip_link(robot)
            self.framing = frame_robot(robot, self.joint_positions)
            size = self.framing.size
            self.grid = self.server.scene.add_grid(
                '/grid', width=4 * size, height=4 * size, cell_size=size / 10,
                section_size=size / 2,
                position=(self.framing.look_at[0], self.framing.look_at[1], self.framing.floor))
            ic = self.server.initial_camera
            ic.position, ic.look_at = self.framing.position, self.framing.look_at
            ic.up = (0.0, 0.0, 1.0)
            ic.near, ic.far = self.framing.near, self.framing.far
            self.link_handles = {}
            poses = robot.link_transforms(self.joint_positions)
            for link, visuals in robot.links.items():
                T = poses[link]
                h = self.server.scene.add_frame(f'/world/robot/{link}', show_axes=False,
                                                position=T[:3, 3], wxyz=wxyz(T))
                self.link_handles[link] = h
                for k, v in enumerate(visuals):
                    self._add_visual(f'/world/robot/{link}/visual_{k}', v)
            tip_pose = poses[self.tip]
            self.target.position = tip_pose[:3, 3]
            self._refresh_obstacles()
            self._show_joints()
        self.reset_camera()

    def _add_visual(self, name: str, v) -> None:
        colour = rgb(v.rgba) if v.rgba else (150, 150, 165)
        pos, q = v.origin[:3, 3], wxyz(v.origin)
        scene = self.server.scene
        if v.kind == 'box':
            scene.add_box(name, color=colour, dimensions=v.size, position=pos, wxyz=q)
        elif v.kind == 'cylinder':
            scene.add_cylinder(name, radius=v.size[0], height=v.size[1], color=colour,
                               position=pos, wxyz=q)
        elif v.kind == 'sphere':
            scene.add_icosphere(name, radius=v.size[0], color=colour, position=pos, wxyz=q)
        elif v.kind == 'mesh':
            try:
                import trimesh
                mesh = trimesh.load(v.mesh.removeprefix('file://'), force='mesh')
                mesh.apply_scale(v.size)
                scene.add_mesh_trimesh(name, mesh, position=pos, wxyz=q)
            except Exception:  # noqa: BLE001 - package:// or missing file: a marker in its place
                scene.add_icosphere(name, radius=0.001, color=(255, 0, 255), position=pos, wxyz=q)

    def set_joint_state(self, names, positions) -> None:
        """Pose the robot (rad or m by joint name); the tip joins the executed trace."""
        with self._lock:
            self.joint_positions.update({n: float(q) for n, q in zip(names, positions)})
            if self.robot is None:
                return
            poses = self.robot.link_transforms(self.joint_positions)
            with self.server.atomic():
                for link, h in self.link_handles.items():
                    T = poses[link]
                    h.position, h.wxyz = T[:3, 3], wxyz(T)
            self._trace.append(poses[self.tip][:3, 3].copy())
            self.frames.tick()

    def link_poses(self) -> dict[str, np.ndarray]:
        """Return the pose (4x4, m, URDF root frame) of every link as the scene holds it now."""
        from snake_msgs_bridge.geometry import quaternion_to_matrix
        out = {}
        with self._lock:
            for link, h in self.link_handles.items():
                T = np.eye(4)
                w, x, y, z = h.wxyz
                T[:3, :3] = quaternion_to_matrix((x, y, z, w))
                T[:3, 3] = h.position
                out[link] = T
        return out

    def base_pose(self) -> np.ndarray:
        """Pose of base_frame in the root frame (identity before the robot is known)."""
        if self.robot is None or self.base_frame not in self.robot.links:
            return np.eye(4)
        return self.robot.link_transforms(self.joint_positions)[self.base_frame]

    def to_base(self, p_root) -> np.ndarray:
        T = self.base_pose()
        return T[:3, :3].T @ (np.asarray(p_root, dtype=float) - T[:3, 3])

    def to_root(self, p_base) -> np.ndarray:
        T = self.base_pose()
        return T[:3, :3] @ np.asarray(p_base, dtype=float) + T[:3, 3]

    def refresh(self) -> None:
        """Redraw the slow parts (trace, status) — called a few times a second."""
        with self._lock:
            if len(self._trace) >= 2:
                pts = np.array(self._trace)
                segs = np.stack([pts[:-1], pts[1:]], axis=1)
                self._trace_handle = self.server.scene.add_line_segments(
                    '/world/trace', segs, colors=(0, 160, 255), thickness=2.0,
                    thickness_units='screen')
            self._show_status()
            self._show_joints()

    # --- obstacles ------------------------------------------------------------------------

    def set_obstacles(self, specs: list[MarkerSpec]) -> None:
        """Show the full obstacle set (ADD specs in base_frame), as /snake/obstacles carries it."""
        with self._lock:
            self.obstacle_specs = {(s.ns, s.id): s for s in specs if s.action == ADD}
            self._refresh_obstacles()
            keys = [f'{ns}/{i}' for ns, i in self.obstacle_specs] or ['-']
            self.obstacle_pick.options = tuple(keys)
            if self.obstacle_pick.value not in keys:
                self.obstacle_pick.value = keys[0]

    def set_margin(self, margin: float) -> None:
        """Set a new clearance margin (m; 0 hides the shells), redrawn at once."""
        with self._lock:
            self.margin = float(margin)
            self._refresh_obstacles()

    def _refresh_obstacles(self) -> None:
        for handles in self._obstacle_handles.values():
            for h in handles:
                h.remove()
        self._obstacle_handles = {}
        base = self.base_pose()
        for key, spec in self.obstacle_specs.items():
            name = f'/world/obstacles/{key[0]}_{key[1]}'
            solid = marker_solid(spec, base)
            handles = [self._add_solid(name, solid)]
            if self.margin > 0:
                handles.append(self._add_solid(f'{name}_margin', margin_shell(solid, self.margin)))
            self._obstacle_handles[key] = handles

    def _add_solid(self, name: str, s: Solid):
        pos, q = s.pose[:3, 3], wxyz(s.pose)
        colour, opacity = rgb(s.rgba), float(s.rgba[3])
        scene = self.server.scene
        if s.kind == SPHERE:
            return scene.add_icosphere(name, radius=s.size[0], color=colour, opacity=opacity,
                                       position=pos, wxyz=q)
        if s.kind == BOX:
            return scene.add_box(name, color=colour, dimensions=s.size, opacity=opacity,
                                 position=pos, wxyz=q)
        if s.kind == CYLINDER:
            return scene.add_cylinder(name, radius=s.size[0], height=s.size[1], color=colour,
                                      opacity=opacity, position=pos, wxyz=q)
        if s.kind == MESH:
            return scene.add_mesh_simple(name, s.vertices, s.faces, color=colour, opacity=opacity,
                                         side='double', position=pos, wxyz=q)
        raise ValueError(f'no solid kind {s.kind!r}')

    def add_obstacle_at_handle(self) -> MarkerSpec:
        """Send an ADD of the chosen shape at the handle (base frame); returns the spec."""
        size = float(self.obstacle_size.value) * 1e-3
        kind = self.obstacle_kind.value
        scale = {SPHERE: (size, size, size), BOX: (size, size, size), CYLINDER: (size, size,
                                                                                 2 * size)}[kind]
        with self._lock:
            used = {i for ns, i in self.obstacle_specs if ns == 'viewer'}
            new_id = next(i for i in range(len(used) + 1) if i not in used)
            pose = np.eye(4)
            pose[:3, 3] = self.to_base(self.target.position)
        spec = MarkerSpec(ns='viewer', id=new_id, action=ADD, kind=kind, scale=np.array(scale),
                          pose=pose,
                          color=(0.3, 0.5, 0.9, 0.7), text=f'viewer {kind} {new_id}')
        self.out.obstacles([spec])
        return spec

    def _spec_of(self, key: str) -> MarkerSpec | None:
        ns, _, i = key.rpartition('/')
        try:
            return self.obstacle_specs.get((ns, int(i)))
        except ValueError:
            return None

    def move_obstacle_to_handle(self, key: str) -> MarkerSpec | None:
        """Send the obstacle 'ns/id' again with its centre at the handle."""
        spec = self._spec_of(key)
        if spec is None:
            return None
        pose = np.array(spec.pose, dtype=float)
        pose[:3, 3] = self.to_base(self.target.position)
        moved = MarkerSpec(ns=spec.ns, id=spec.id, action=ADD, kind=spec.kind, scale=spec.scale,
                           pose=pose,
                           points=spec.points, color=spec.color, text=spec.text)
        self.out.obstacles([moved])
        return moved

    def delete_obstacle(self, key: str) -> MarkerSpec | None:
        """Send a DELETE of obstacle 'ns/id'."""
        spec = self._spec_of(key)
        if spec is None:
            return None
        deletion = MarkerSpec(ns=spec.ns, id=spec.id, action=DELETE)
        self.out.obstacles([deletion])
        return deletion

    # --- operator input -------------------------------------------------------------------

    def _on_target_drag(self) -> None:
        if self.stream_box.value:
            self.out.target(self.to_base(self.target.position))

    def drag_target(self, p_base) -> None:
        """Move the handle to p (m, base frame) as a drag in the page does."""
        self.target.position = self.to_root(p_base)
        self._on_target_drag()

    def add_via_point(self) -> np.ndarray:
        """Make the handle's position (base frame) the next via-point."""
        p = self.to_base(self.target.position)
        with self._lock:
            self.via_points.append(p)
            self._show_via_points(self.via_points)
        return p

    def clear_via_points(self) -> None:
        with self._lock:
            self.via_points = []
            self._show_via_points([])

    def request_plan(self) -> np.ndarray | None:
        """Send a plan request through the via-points; None (nothing sent) if there are none."""
        with self._lock:
            points = np.array(self.via_points)
        if not len(points):
            for client in self.server.get_clients().values():
                client.add_notification('No via-points', 'Add via-points at the handle first.',
                                        auto_close_seconds=4.0, color='yellow')
            return None
        self.out.plan(points)
        return points

    def stop(self) -> None:
        self.out.stop()

    # --- plan, IK, status -----------------------------------------------------------------

    def _show_via_points(self, points_base) -> None:
        for h in self._plan_handles:
            if getattr(h, 'name', '').startswith('/world/plan/via_'):
                h.remove()
        self._plan_handles = [h for h in self._plan_handles
                              if not h.name.startswith('/world/plan/via_')]
        for k, p in enumerate(points_base):
            self._plan_handles.append(self.server.scene.add_icosphere(
                f'/world/plan/via_{k}', radius=0.0012, color=(255, 140,
                                                              0), position=self.to_root(p)))

    def set_plan_request(self, points_base) -> None:
        """Via-points of a plan request heard on the topic (m, base frame)."""
        with self._lock:
            self.via_points = [np.asarray(p, dtype=float) for p in points_base]
            self._show_via_points(self.via_points)

    def set_trajectory(self, joint_names, positions) -> None:
        """Draw the planned trajectory (rows of joint positions) as the tip's path."""
        with self._lock:
            if self.robot is None or not len(positions):
                return
            path = tip_path(self.robot, joint_names, np.asarray(positions, dtype=float), self.tip)
            if len(path) >= 2:
                self.server.scene.add_spline_catmull_rom('/world/plan/path', path, thickness=3.0,
                                                         thickness_units='screen',
                                                         color=(255, 100, 0))

    def ik_request(self, key: int, p_base) -> None:
        with self._lock:
            self._ik_targets[key] = np.asarray(p_base, dtype=float)
            self.server.scene.add_icosphere(f'/world/ik/{key}/target', radius=0.001,
                                            color=(120, 120, 255), opacity=0.6,
                                            position=self.to_root(p_base))
            while len(self._ik_targets) > 200:
                old = next(iter(self._ik_targets))
                self._ik_targets.pop(old)
                self.server.scene.remove_by_name(f'/world/ik/{old}')

    def ik_result(self, key: int, level: int, reached_base=None) -> None:
        """Colour an IK request by its status; show the reached point (FK of the solution)."""
        with self._lock:
            colour = LEVEL_COLOURS.get(level, (120, 120, 120))
            target = self._ik_targets.get(key)
            if target is not None:
                self.server.scene.add_icosphere(f'/world/ik/{key}/target', radius=0.001,
                                                color=colour,
                                                opacity=0.6, position=self.to_root(target))
            if reached_base is not None:
                self.server.scene.add_icosphere(f'/world/ik/{key}/reached', radius=0.0006,
                                                color=colour,
                                                position=self.to_root(reached_base))

    def reached_by(self, joint_names, positions) -> np.ndarray | None:
        """Tip position (base frame) of a joint solution, by the URDF."""
        if self.robot is None:
            return None
        q = dict(self.joint_positions)
        q.update(zip(joint_names, positions))
        poses = self.robot.link_transforms(q)
        return self.to_base(poses[self.tip][:3, 3])

    def set_status(self, node: str, level: int, message: str, values: dict) -> None:
        with self._lock:
            self.statuses[node] = (level, message, dict(values))

    def min_clearance(self) -> tuple[float, str] | None:
        """Return the latest clearance any status reports (m) and who reported it."""
        found = []
        for node, (_, _, values) in self.statuses.items():
            for key in ('clearance_m', 'min_clearance_m'):
                try:
                    found.append((float(values[key]), f'{node} {key}'))
                except (KeyError, ValueError):
                    pass
        return min(found) if found else None

    def _show_status(self) -> None:
        rows = ['| node | level | message |', '|---|---|---|']
        for node in sorted(self.statuses):
            level, message, _ = self.statuses[node]
            rows.append(f'| {node} | {LEVEL_NAMES.get(level, level)} | {message[:80]} |')
        clear = self.min_clearance()
        shown = f'{clear[0] * 1e3:.2f} mm ({clear[1]})' if clear else 'not reported'
        text = (f'**min clearance**: {shown} · margin {self.margin * 1e3:.2f} mm · '
                f'shown {self.frames.rate():.0f} joint states/s\n\n')
        self.status_md.content = text + '\n'.join(rows)

    def _show_joints(self) -> None:
        if self.robot is None:
            return
        rows = ['| joint | position | limits |', '|---|---|---|']
        for j in self.robot.moving_joints:
            q = self.joint_positions.get(j.name, 0.0)
            unit = 'mm' if j.type == 'prismatic' else 'rad'
            f = 1e3 if unit == 'mm' else 1.0
            near = ' **at limit**' if (q <= j.lower + 1e-9 or q >= j.upper - 1e-9) else ''
            rows.append(f'| {j.name} | {q * f:.3f} {unit}{near} | [{j.lower * f:.3f}, '
                        f'{j.upper * f:.3f}] |')
        self.joints_md.content = '\n'.join(rows)

    def close(self) -> None:
        self.server.stop()
