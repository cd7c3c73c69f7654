"""
The launch file's teleop arguments.

The launch file's teleop arguments (ros2 launch is not installed here: read as Python): speed_scale
and command_timeout are declared and reach teleop_node as floats, so `ros2 launch snake_planner
snake.launch.py teleop:=true speed_scale:=0.02 command_timeout:=0.6` (docs/teleop.md) sets them;
their defaults are teleop_node's own.
"""
import ast
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
LAUNCH = ROOT / 'snake_planner' / 'launch' / 'snake.launch.py'
CONFIG = ROOT / 'snake_planner' / 'config' / 'teleop_node.yaml'


def _calls(tree, name):
    return [c for c in ast.walk(tree)
            if isinstance(c, ast.Call) and getattr(c.func, 'id', None) == name]


def test_speed_scale_and_command_timeout_are_launch_arguments_of_teleop_node():
    tree = ast.parse(LAUNCH.read_text())
    declared = {c.args[0].value: {k.arg: k.value for k in c.keywords}
                for c in _calls(tree, 'DeclareLaunchArgument')}
    defaults = yaml.safe_load(CONFIG.read_text())['/**/teleop_node']['ros__parameters']
    teleop = next(c for c in _calls(tree, 'Node')
                  if any(k.arg == 'executable' and k.value.value == 'teleop_node'
                         for k in c.keywords))
    params = next(k.value for k in teleop.keywords if k.arg == 'parameters')
    given = {}
    for d in (e for e in params.elts if isinstance(e, ast.Dict)):
        for k, v in zip(d.keys, d.values):
            given[k.value] = v
    for name in ('speed_scale', 'command_timeout'):
        assert name in declared
        assert float(declared[name]['default_value'].value) == defaults[name]
        value = given[name]          # ParameterValue(LaunchConfiguration(name), value_type=float)
        assert isinstance(value, ast.Call) and value.func.id == 'ParameterValue'
        assert value.args[0].func.id == 'LaunchConfiguration'
        assert value.args[0].args[0].value == name
        assert {k.arg: k.value.id for k in value.keywords} == {'value_type': 'float'}
