"""
obstacle_node: owns the obstacle set.

Loads a scene file, publishes the whole set as a MarkerArray on /snake/obstacles (reliable,
transient_local: late joiners get it; a DELETEALL leads so RViz drops stale markers), applies
updates from /snake/obstacles/update (ADD/MODIFY, DELETE by ns + id, DELETEALL) and republishes.

Every update gets one DiagnosticArray on /snake/obstacles/status, stamped like the update's
first marker: OK when every marker was
applied, ERROR when some were rejected (the others still apply), with 'reason' (the first
rejection's), 'rejected' ('ns/id:reason' items), 'applied' and 'obstacles' counts.
"""
from __future__ import annotations

from rclpy.node import Node
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import bad_stamp_status, ERROR, make_status, OK
from snake_msgs_bridge.markers import marker_array_to_specs, specs_to_marker_array
from snake_msgs_bridge.parameters import NodeParameters
from snake_msgs_bridge.spin import spin_node
from snake_msgs_bridge.stamps import time_to_ns

from .obstacle_markers import apply_specs, obstacle_to_spec
from .obstacles import load_scene, ObstacleError, ObstacleSet, scene_path


class ObstacleNode(Node):

    def __init__(self, **kwargs):
        super().__init__('obstacle_node', **kwargs)
        params = NodeParameters(self)
        scene = params.declare(
            'scene',
            'default',
            "Scene to load: a built-in name ('default', 'empty', "
            "'cluttered', 'impossible') or a path to a scene YAML file (poses in base_link, "
            'SI units); setting it at run time replaces the whole obstacle set with the '
            "scene's (updates since are dropped), republishes it and reports 'scene_loaded'",
            check=self._scene_problem,
            apply=self._load_scene,
        )
        path = scene_path(scene)
        self.obstacles = ObstacleSet(load_scene(path, topics.BASE_FRAME))
        self.get_logger().info(f'loaded {len(self.obstacles)} obstacles from {path}')
        self._set_pub = self.create_publisher(topics.OBSTACLES.msg_class, topics.OBSTACLES.name,
                                              topics.OBSTACLES.qos)
        self._status_pub = self.create_publisher(topics.OBSTACLES_STATUS.msg_class,
                                                 topics.OBSTACLES_STATUS.name,
                                                 topics.OBSTACLES_STATUS.qos)
        self.create_subscription(topics.OBSTACLES_UPDATE.msg_class, topics.OBSTACLES_UPDATE.name,
                                 self._on_update, topics.OBSTACLES_UPDATE.qos)
        self._publish_set()

    @staticmethod
    def _scene_problem(scene: str) -> str | None:
        try:
            load_scene(scene_path(scene), topics.BASE_FRAME)
        except ObstacleError as e:
            return f'cannot load the scene ({e.reason}): {e}'
        except OSError as e:
            return f'cannot load the scene ({type(e).__name__}): {e}'
        return None

    def _load_scene(self, scene: str) -> None:
        path = scene_path(scene)
        self.obstacles = ObstacleSet(load_scene(path, topics.BASE_FRAME))
        self.get_logger().info(f'loaded {len(self.obstacles)} obstacles from {path}')
        self._publish_set()
        self._status_pub.publish(
            make_status(
                self.get_name(),
                self._now_ns(),
                OK,
                f'scene {scene!r} loaded: {len(self.obstacles)} obstacles',
                'scene_loaded',
                {'scene': str(path), 'obstacles': len(self.obstacles)},
                topics.BASE_FRAME,
            )
        )

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _publish_set(self) -> None:
        specs = [obstacle_to_spec(o) for o in self.obstacles.obstacles()]
        self._set_pub.publish(specs_to_marker_array(specs, self._now_ns(), topics.BASE_FRAME,
                                                    clear_first=True))

    def _on_update(self, msg) -> None:
        first = msg.markers[0].header.stamp if msg.markers else None
        if first is not None and (bad := bad_stamp_status(
                self.get_name(), first,
                'update not applied: the header.stamp of its first marker')) is not None:
            self._status_pub.publish(bad)   # not a ROS time: answered with the stamp as sent
            return
        stamp = time_to_ns(msg.markers[0].header.stamp) if msg.markers else self._now_ns()
        specs, bad = marker_array_to_specs(msg, topics.BASE_FRAME)
        rejected = [(r.ns, r.id, r.error) for r in bad] + apply_specs(self.obstacles, specs)
        applied = len(msg.markers) - len(rejected)
        self._publish_set()
        values = {'applied': applied, 'obstacles': len(self.obstacles),
                  'rejected': [f'{ns}/{i}:{e.reason}' for ns, i, e in rejected]}
        if rejected:
            for ns, i, e in rejected:
                self.get_logger().warning(f'rejected marker {ns}/{i} ({e.reason}): {e}')
            message = f'{len(rejected)} of {len(msg.markers)} markers rejected: ' + '; '.join(
                str(e) for *_, e in rejected)
            status = make_status(self.get_name(), stamp, ERROR, message, rejected[0][2].reason,
                                 values, topics.BASE_FRAME)
        else:
            status = make_status(self.get_name(), stamp, OK,
                                 f'{applied} markers applied; {len(self.obstacles)} obstacles',
                                 'ok', values, topics.BASE_FRAME)
        self._status_pub.publish(status)


def main(args=None) -> None:
    spin_node(ObstacleNode, args, logger_name='obstacle_node')


if __name__ == '__main__':
    main()
