"""
A bad start-up parameter ends every node the same way.

Exactly one line `[FATAL] [<time>] [<node>]: cannot start (<reason>): <message>` (rclpy's console
format), exit status 1, no traceback. Each installed executable gets bad values of several kinds
(wrong choice, out of range, NaN, wrong type, wrong size, a missing file).
"""

from pathlib import Path
import re
import subprocess

import pytest
from snake_msgs_bridge.testing.isolation import executable_path, ros_args

BROKEN_YAML = str(Path(__file__).parent / 'data' / 'broken_robot.yaml')

BAD = [
    ('snake_description', 'description_node', {'model_file': '/nowhere/robot.yaml'}),
    ('snake_description', 'description_node', {'model_file': '/etc/hostname'}),  # not a robot
    ('snake_kinematics', 'ik_node', {'insertion_mode': 'bogus'}),
    ('snake_kinematics', 'ik_node', {'weights': '[1.0, 2.0]'}),
    ('snake_kinematics', 'ik_node', {'model_file': '/nowhere/robot.yaml'}),
    ('snake_dynamics', 'robot_node', {'mode': 'bogus'}),
    ('snake_dynamics', 'robot_node', {'publish_rate': 100}),  # an integer for a double
    ('snake_dynamics', 'robot_node', {'publish_rate': 'nan'}),
    ('snake_dynamics', 'robot_node', {'initial_positions': '[0.0, 0.0]'}),
    ('snake_dynamics', 'torque_node', {'tip_wrench': '[1.0, .nan, 0.0, 0.0, 0.0, 0.0]'}),
    ('snake_dynamics', 'torque_node', {'queue_depth': 0}),
    ('snake_planner', 'obstacle_node', {'scene': '/nowhere/scene.yaml'}),
    ('snake_planner', 'planner_node', {'speed_scale': 5.0}),
    ('snake_planner', 'planner_node', {'profile': 'bogus'}),
    ('snake_planner', 'planner_node', {'model_file': BROKEN_YAML}),  # a YAML syntax error
    ('snake_viewer', 'viewer', {'port': 70000}),
    # not this machine's address: viser's server thread failed and the node hung, deaf to
    # signals (found driving the viewer)
    ('snake_viewer', 'viewer', {'host': '192.0.2.1'}),
    ('snake_planner', 'teleop_node', {'max_tip_speed': -1.0}),
    ('snake_msgs_bridge', 'recorder', {'compression': 'rar'}),
    ('snake_msgs_bridge', 'replayer', {'rate': -1.0}),
]


@pytest.mark.system
@pytest.mark.parametrize(
    'package, executable, params', BAD, ids=[f'{e}-{next(iter(p))}' for _, e, p in BAD]
)
def test_a_bad_parameter_is_one_fatal_line_and_exit_1(package, executable, params):
    cmd = [str(executable_path(package, executable)), *ros_args(params)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    out = done.stdout + done.stderr
    assert done.returncode == 1, out
    assert 'Traceback' not in out, out
    fatal = [line for line in out.splitlines() if '[FATAL]' in line]
    name = next(iter(params))
    assert len(fatal) == 1, out
    m = re.fullmatch(
        rf'\[FATAL\] \[\d+\.\d+\] \[{executable}\]: cannot start \((\w+)\): (.+)', fatal[0]
    )
    assert m, fatal[0]
    assert name in m.group(2), fatal[0]  # the message names the parameter
