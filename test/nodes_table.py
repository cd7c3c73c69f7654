"""
docs/nodes.md's parameter table, generated from the live declarations.

Every node class of every installed executable (the console_scripts of each package's setup.py) is
built in-process with its defaults and its declared parameters are read back from rclpy
(snake_msgs_bridge.parameters.parameter_rows). A parameter another module adds later appears
without a hand-kept list.

    ./snake exec python test/nodes_table.py > docs/nodes.md
"""

from __future__ import annotations

import ast
import contextlib
import importlib
import inspect
from pathlib import Path
import sys
import tempfile

import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from snake_msgs_bridge.parameters import markdown_table, parameter_rows, ParameterRow

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / 'test' / 'data'

HEADER = """# Nodes and their parameters

Generated from the nodes' own declarations by `./snake exec python test/nodes_table.py >
docs/nodes.md` (test/test_nodes_table.py fails when this file and the code disagree).

Every parameter is either **live** — a runtime set (`ros2 param set /planner_node
speed_scale 0.5`, i.e. the `/<node>/set_parameters` service) is validated (type, range,
NaN/inf, sizes, choices) and applied at once, a bad value refused with the reason — or
**read-only**: fixed at start-up, a runtime set is refused with
`Trying to set a read-only parameter: <name>` (restart the node with `--ros-args -p
<name>:=<value>` to change it). A bad start-up value ends the node with one line
`[FATAL] [...] [<node>]: cannot start (<reason>): <message>` and exit status 1.
Every node also has rclpy's own `use_sim_time` (live) and
`start_type_description_service` (read-only).

Namespaces: topic names are relative (README, "Topics"), so `--ros-args -r __ns:=/left`
or `ros2 launch snake_planner snake.launch.py namespace:=left` moves a whole stack; the
installed config files are keyed `/**/<node>` and apply in any namespace.

"""


def console_scripts(setup_py: Path) -> list[tuple[str, str]]:
    """(Execute, 'module:function') of a setup.py's console_scripts."""
    tree = ast.parse(setup_py.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for k, v in zip(node.keys, node.values):
                if isinstance(k, ast.Constant) and k.value == 'console_scripts':
                    return [tuple(s.strip() for s in e.value.split('=')) for e in v.elts]
    return []


def node_classes() -> list[tuple[str, type]]:
    """(Execute, Node subclass defined in its module) for every installed executable."""
    found = []
    for setup_py in sorted(ROOT.glob('snake_*/setup.py')):
        for exe, target in console_scripts(setup_py):
            module_name, function = target.split(':')
            # snake_msgs_bridge.startup's entries name the node's module
            entry = getattr(importlib.import_module(module_name), function)
            module = importlib.import_module(getattr(entry, 'module', module_name))
            for _, cls in inspect.getmembers(module, inspect.isclass):
                if issubclass(cls, Node) and cls is not Node and cls.__module__ == module.__name__:
                    found.append((exe, cls))
    return sorted(found, key=lambda e: e[0])


def construction_overrides(exe: str, scratch: Path) -> list[Parameter]:
    """
    Return what a node needs to be built at all.

    The recorder creates its file, the replayer reads one.

    The table still shows the declared defaults.
    """
    if exe == 'recorder':
        return [Parameter('output', value=str(scratch / 'nodes_table.mcap'))]
    if exe == 'replayer':
        return [Parameter('file', value=str(sorted(DATA.glob('*.mcap'))[0]))]
    return []


def build_nodes(context: Context, scratch: Path) -> list[Node]:
    """Every node class built with its defaults in `context` (caller destroys them)."""
    nodes = []
    for exe, cls in node_classes():
        nodes.append(
            cls(context=context, parameter_overrides=construction_overrides(exe, scratch))
        )
    return nodes


def close(node: Node) -> None:
    finish = getattr(node, 'finish', None)
    if callable(finish):
        finish()
    node.destroy_node()


def all_rows() -> list[ParameterRow]:
    """Return the parameter rows of every node, in executable order."""
    context = Context()
    rclpy.init(context=context)
    rows = []
    try:
        with tempfile.TemporaryDirectory() as scratch:
            for node in build_nodes(context, Path(scratch)):
                try:
                    rows += parameter_rows(node)
                finally:
                    close(node)
    finally:
        rclpy.try_shutdown(context=context)
    return rows


def document() -> str:
    """Return the whole of docs/nodes.md."""
    return HEADER + markdown_table(all_rows()) + '\n'


if __name__ == '__main__':
    out = sys.stdout
    with contextlib.redirect_stdout(sys.stderr):  # servers' banners (viser) are not the table
        text = document()
    out.write(text)
