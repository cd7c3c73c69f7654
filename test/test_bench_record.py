"""
bench/record.py: ./snake bench's sections of docs/benchmarks.md and the README headline.

A section is replaced in place (other sections and text kept), plain-text output keeps its
columns in a code block, a failed or --no-docs run leaves the file alone, and the headline
table takes each figure from the row and column its HEADLINE entry names.
"""
import sys

from bench import record


def test_a_section_is_written_once_and_replaced_in_place(tmp_path, monkeypatch):
    monkeypatch.setattr(record, 'DOC', tmp_path / 'benchmarks.md')
    record.DOC.write_text('# Benchmarks\n\nintro kept\n')
    record.write_section('a', ['| x |', '|---|', '| 1 |'], './snake bench a', '0 / 0 / 0')
    record.write_section('b', ['col   col', '1     2'], './snake bench b', '0 / 0 / 0')
    record.write_section('a', ['| x |', '|---|', '| 2 |'], './snake bench a', '0 / 0 / 0')
    text = record.DOC.read_text()
    assert text.startswith('# Benchmarks\n\nintro kept\n')
    assert text.count(record.markers('a')[0]) == 1 and text.count('## a') == 1
    assert '| 2 |' in record.section(text, 'a') and '| 1 |' not in text
    assert '```\ncol   col\n1     2\n```' in record.section(text, 'b')
    assert 'machine: ' in record.section(text, 'b') and 'command: ./snake bench b' in text


def test_a_failed_or_no_docs_run_leaves_the_file_alone(tmp_path, monkeypatch):
    monkeypatch.setattr(record, 'DOC', tmp_path / 'benchmarks.md')
    monkeypatch.setattr(record, 'README', tmp_path / 'README.md')
    record.DOC.write_text('# Benchmarks\n')
    (tmp_path / 'README.md').write_text('front\n')
    calls = []

    class Child:

        def __init__(self, argv, **kwargs):
            calls.append(argv)
            self.stdout = iter(['| t |\n'])
            self.rc = 0 if '--ok' in argv else 3

        def wait(self):
            return self.rc

    monkeypatch.setattr(record.subprocess, 'Popen', Child)
    assert record.main(['x', '--fail']) == 3
    assert record.main(['x', '--ok', '--no-docs']) == 0
    assert record.DOC.read_text() == '# Benchmarks\n'
    assert record.main(['x', '--ok']) == 0
    assert '| t |' in record.section(record.DOC.read_text(), 'x')
    assert calls[0][:3] == [sys.executable, '-m', 'bench.x']


def test_the_headline_takes_each_figure_from_its_row_and_column():
    rows = {'ik': '| ours, single (seeded by previous point) | 130 | 7.5 µs | 20 µs |',
            'dynamics': '| ours, single call Dynamics.rnea   |   6.00 | <= 20 |',
            'planner': '| n=20  planner, default scene, per via-point |  0.9 ± 0.1 | 0.8 |',
            'planner_smooth': '| default | 20 | 3.7 / 2.5 / 0.6 | 5.4 / 4.1 / 1.4 |'}
    text = ''.join(f'{record.markers(n)[0]}\n| h |\n|---|\n{r}\n{record.markers(n)[1]}\n'
                   for n, r in rows.items())
    table = record.headline_table(text)
    assert '| 7.5 µs |' in table and '| 6.00 µs |' in table
    assert '| 0.9 ± 0.1 ms |' in table and '| 2.5 s |' in table
    assert record.headline_table('').count('not measured yet') == len(record.HEADLINE)
