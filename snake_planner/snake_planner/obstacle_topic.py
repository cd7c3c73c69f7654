"""
The obstacle set a MarkerArray on /snake/obstacles describes (no rclpy).

planner_node and teleop_node follow the full set obstacle_node publishes: every marker in
base_link, every ADD a valid obstacle (obstacle_markers.spec_to_obstacle), else the whole
message is refused with the first marker's typed reason.
"""
from __future__ import annotations

from snake_msgs_bridge import topics
from snake_msgs_bridge.markers import marker_array_to_specs
from visualization_msgs.msg import MarkerArray

from .obstacle_markers import obstacles_from_specs
from .obstacles import Obstacle


def obstacles_from_marker_array(msg: MarkerArray,
                                frame: str = topics.BASE_FRAME) -> tuple[Obstacle, ...]:
    """
    Return the obstacles of a full-set MarkerArray (poses in `frame`, m).

    Raises MessageError (e.g. 'wrong_frame', 'bad_size', 'not_convex') on the first marker
    that is not a valid obstacle in that frame.
    """
    specs, rejected = marker_array_to_specs(msg, frame)
    if rejected:
        raise rejected[0].error
    return obstacles_from_specs(specs)
