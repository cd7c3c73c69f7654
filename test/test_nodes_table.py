"""
docs/nodes.md is the table of the nodes' live declarations.

docs/nodes.md is the table of the nodes' live declarations, and every declared parameter goes
through snake_msgs_bridge.parameters (so it is live or read-only, never a value read once and then
ignored).
"""

from pathlib import Path

from nodes_table import build_nodes, close, document, node_classes
import rclpy
from rclpy.context import Context
from snake_msgs_bridge.parameters import RCLPY_PARAMETERS, registry_of

DOC = Path(__file__).resolve().parent.parent / 'docs' / 'nodes.md'


def test_docs_nodes_md_is_generated_from_the_declarations():
    assert (
        DOC.read_text() == document()
    ), 'docs/nodes.md is stale: ./snake exec python test/nodes_table.py > docs/nodes.md'


def test_every_installed_node_declares_every_parameter_live_or_read_only(tmp_path):
    assert {exe for exe, _ in node_classes()} >= {
        'description_node',
        'robot_node',
        'ik_node',
        'torque_node',
        'obstacle_node',
        'planner_node',
        'teleop_node',
        'recorder',
        'replayer',
    }
    context = Context()
    rclpy.init(context=context)
    try:
        for node in build_nodes(context, tmp_path):
            try:
                reg = registry_of(node)
                declared = set(node.get_parameters_by_prefix('')) - set(RCLPY_PARAMETERS)
                assert reg is not None and declared == set(
                    reg.names
                ), f'{node.get_name()}: declared outside NodeParameters: ' \
                    f'{declared - set(reg.names if reg else ())}'
                for name in reg.names:
                    assert node.describe_parameter(name).read_only == (not reg.is_live(name)), name
            finally:
                close(node)
    finally:
        rclpy.try_shutdown(context=context)
