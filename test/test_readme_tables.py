"""
The README's tables agree with their sources.

The nodes and topics tables with the topic registry and the console_scripts every package
installs; the headline figures with docs/benchmarks.md.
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
    installed = {(p.parent.name, exe)
                 for p in ROOT.glob('snake_*/setup.py') for exe in _console_scripts(p)}
    assert rows == installed


def test_headline_figures_are_those_docs_benchmarks_md_holds():
    """The front page's headline table is the one bench/record.py makes from the benchmarks."""
    from bench.record import headline_table   # what ./snake bench writes there
    assert headline_table((ROOT / 'docs' / 'benchmarks.md').read_text()) in README
