"""
testkit/phases.py against the tree: every listed test exists, and each file has one phase.

The lists are read by conftest.py and the `snake` script; a file renamed or removed would
otherwise drop out of its phase without a word (a SERIAL entry that names nothing selects
nothing, and the test it meant would run in the parallel phase).
"""
import ast
from pathlib import Path

from testkit.phases import COMPUTE, LONG_FIRST, phase_of, SERIAL, serial_files, SERIAL_HEAVY

ROOT = Path(__file__).resolve().parents[1]


def functions_named_test(path: Path) -> set:
    tree = ast.parse(path.read_text())
    return {n.name for n in tree.body
            if isinstance(n, ast.FunctionDef) and n.name.startswith('test')}


def test_every_listed_file_and_test_exists():
    for entry in list(SERIAL) + list(COMPUTE) + list(LONG_FIRST) + list(SERIAL_HEAVY):
        file, _, name = entry.partition('::')
        assert (ROOT / file).is_file(), entry
        if name:
            assert name in functions_named_test(ROOT / file), entry


def test_no_compute_file_holds_a_serial_test():
    assert not set(serial_files()) & set(COMPUTE)
    assert len(set(COMPUTE)) == len(COMPUTE)
    assert {phase_of(f) for f in COMPUTE} == {'compute'}


def test_the_heavy_serial_tests_are_serial():
    # one work unit of the serial phase's scheduler (conftest.py): outside it, nothing
    assert {phase_of(entry) for entry in SERIAL_HEAVY} == {'serial'}
