"""
The read-only parameter model_file every node that needs the robot declares.

An empty value means the built-in snake.yaml of snake_description; a file that is not a
robot YAML stops the node at start-up with one FATAL line (parameters.at_startup, reason
'bad_model_file' unless the loader names a more precise one).
"""
from __future__ import annotations

from snake_msgs_bridge.parameters import at_startup, NodeParameters

from .model import load_model, RobotModel

DESCRIPTION = 'Robot YAML (empty: the built-in snake.yaml of snake_description)'


def declare_model(params: NodeParameters) -> RobotModel:
    """Declare model_file (read-only) on a node's parameters; return the robot it names."""
    path = params.declare('model_file', '', DESCRIPTION)
    return at_startup('bad_model_file', 'model_file', load_model, path or None)
