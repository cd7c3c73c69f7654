"""
The README's nodes and topics tables agree with the code.

The topic registry and the console_scripts every package installs.
"""
import ast
from pathlib import Path

from snake_msgs_bridge import topics

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / 'README.md').read_text()


def test_topic_table_is_the_registry():
    assert topics.markdown_table() in README


def _console_scripts(setup_py: Path) -> set[str]:
    tree = ast.parse(setup_py.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for k, v in zip(node.keys, node.values):
                if isinstance(k, ast.Constant) and k.value == 'console_scripts':
                    return {e.value.split('=')[0].strip() for e in v.elts}
    return set()


def test_node_table_lists_exactly_the_installed_executables():
    section = README.split('## Nodes and topics', 1)[1].split('\n## ', 1)[0]
    rows = {tuple(c.strip() for c in line.strip('|').split('|')[:2])
            for line in section.splitlines() if line.startswith('| snake_')}
    installed = {(p.parent.name, exe) for p in ROOT.glob('snake_*/setup.py')
                 for exe in _console_scripts(p)}
    assert rows == installed
