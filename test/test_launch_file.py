"""The launch file (ros2 launch is not installed here): it parses as Python, it is installed,
and every Node it names is an executable that exists after the build, with its config."""
import ast
from pathlib import Path

from snake_msgs_bridge.testing.isolation import executable_path

ROOT = Path(__file__).resolve().parent.parent
LAUNCH = ROOT / 'snake_planner' / 'launch' / 'snake.launch.py'
FULL_INSTALL_ONLY = {'robot_state_publisher', 'rviz2'}   # rviz:=true; not installable here


def _nodes(tree):
    for call in ast.walk(tree):
        if isinstance(call, ast.Call) and getattr(call.func, 'id', None) == 'Node':
            kw = {k.arg: k.value for k in call.keywords}
            yield kw['package'].value, kw['executable'].value, kw.get('parameters')


def test_launch_file_names_only_installed_executables_and_configs():
    tree = ast.parse(LAUNCH.read_text())
    nodes = list(_nodes(tree))
    assert {exe for _, exe, _ in nodes} == {'description_node', 'robot_node', 'ik_node', 'torque_node',
                                            'obstacle_node', 'planner_node', 'teleop_node', 'recorder',
                                            'viewer', 'robot_state_publisher', 'rviz2'}
    for package, executable, params in nodes:
        if package in FULL_INSTALL_ONLY:
            continue
        exe = executable_path(package, executable)
        assert exe.is_file(), f'{package}/{executable} is not installed'
        configs = [c for c in ast.walk(params) if isinstance(c, ast.Call) and getattr(c.func, 'id', '') == 'config']
        for c in configs:
            pkg, node = (a.value for a in c.args)
            installed = exe.parent.parent.parent / 'share' / pkg / 'config' / f'{node}.yaml'
            assert installed.is_file(), f'missing config {installed}'
    assert (executable_path('snake_planner', 'planner_node').parent.parent.parent
            / 'share' / 'snake_planner' / 'launch' / 'snake.launch.py').is_file()
    share = executable_path('snake_viewer', 'viewer').parent.parent.parent / 'share' / 'snake_viewer' / 'config'
    assert (share / 'snake.rviz').is_file() and (share / 'foxglove_layout.json').is_file()
