"""
Run a benchmark and write its section of docs/benchmarks.md (what `./snake bench NAME` does).

The benchmark bench/NAME.py runs as the module bench.NAME in a child process; its standard
output goes to the terminal as it comes and, when it exits 0, into the section of NAME in
docs/benchmarks.md between the markers

    <!-- bench NAME: begin (written by ./snake bench NAME) -->
    <!-- bench NAME: end -->

headed by the machine line, the load average at start and end, the date (UTC) and the
command. A benchmark that writes its own section (bench/ik.py) is left to do so; `--no-docs`
among the arguments, or a failed run, leaves the file as it was. No figure in the docs is
typed by hand: the README's headline table is rewritten from this file after every run
(HEADLINE) and checked against it (test/test_readme_tables.py).
"""
from __future__ import annotations

import datetime
import os
from pathlib import Path
import re
import subprocess
import sys

from snake_msgs_bridge.testing.machine import describe

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / 'docs' / 'benchmarks.md'
README = ROOT / 'README.md'
HEADLINE_MARKERS = ('<!-- headline: begin (written by ./snake bench from docs/benchmarks.md) -->',
                    '<!-- headline: end -->')
# The front page's headline figures: (figure, section, row label, column, part of a
# ' / '-separated cell or None, unit, the paper's figure).
HEADLINE = (
    ('IK, one paper-circle target, seeded by the previous one (median)', 'ik',
     'ours, single (seeded by previous point)', 2, None, '', '61 ms (mean)'),
    ('inverse dynamics, one call', 'dynamics', 'ours, single call Dynamics.rnea', 1, None,
     ' µs', '57 ms'),
    ('planning with avoidance, per via-point (n = 20, default scene)', 'planner',
     'n=20  planner, default scene, per via-point', 1, None, ' ms', '3576 ± 1688 ms'),
    ('motion, first to last via-point, smooth profile (n = 20, default scene)',
     'planner_smooth', 'default', 2, 1, ' s', '≈ 0.623 s (limits not stated)'),
)


def markers(name: str) -> tuple[str, str]:
    """Return the begin and end markers of the section of benchmark `name`."""
    return (f'<!-- bench {name}: begin (written by ./snake bench {name}) -->',
            f'<!-- bench {name}: end -->')


def section(text: str, name: str) -> str | None:
    """Return the body of the section of `name` in `text` (between its markers), or None."""
    begin, end = markers(name)
    found = re.search(re.escape(begin) + '(.*?)' + re.escape(end), text, flags=re.S)
    return found.group(1) if found else None


def table_rows(text: str) -> list[list[str]]:
    """Return the cells (stripped) of every markdown table row in `text`."""
    return [[c.strip() for c in line.strip().strip('|').split('|')]
            for line in text.splitlines() if line.startswith('|')]


def headline_table(benchmarks: str) -> str:
    """Return the front page's headline table, every figure read from `benchmarks`."""
    lines = ['| figure | ours | paper | from |', '|---|---|---|---|']
    for figure, name, label, column, part, unit, paper in HEADLINE:
        body, value = section(benchmarks, name), 'not measured yet'
        rows = [r for r in table_rows(body or '') if r and r[0] == label]
        if name == 'planner_smooth':   # rows keyed by scene and n
            rows = [r for r in table_rows(body or '') if r[:2] == [label, '20']]
        if rows:
            cell = rows[0][column]
            value = (cell.split(' / ')[part].strip() if part is not None else cell) + unit
        lines.append(f'| {figure} | {value} | {paper} | [bench {name}](docs/benchmarks.md) |')
    return '\n'.join(lines)


def write_headline() -> None:
    """Rewrite the headline table of README.md (between its markers) from docs/benchmarks.md."""
    begin, end = HEADLINE_MARKERS
    text = README.read_text(encoding='utf-8')
    block = '\n'.join([begin, headline_table(DOC.read_text(encoding='utf-8')), end])
    if begin in text and end in text:
        text = re.sub(re.escape(begin) + '.*?' + re.escape(end), lambda _: block, text,
                      flags=re.S)
        README.write_text(text, encoding='utf-8')


def load() -> str:
    """Return the 1, 5 and 15 minute load averages (the machine is shared)."""
    return ' / '.join(f'{v:.1f}' for v in os.getloadavg())


def write_section(name: str, lines: list[str], command: str, load_start: str) -> None:
    """Rewrite the section of `name` in docs/benchmarks.md with this run's output lines."""
    begin, end = markers(name)
    now = datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')
    head = [f'machine: {describe()}', f'load average at start: {load_start}; run {now}',
            f'command: {command}', '']

    def breaks(text_lines):   # markdown line breaks, tables left as they are
        return [ln if ln.startswith('|') or not ln.strip() else f'{ln}  ' for ln in text_lines]

    if any(ln.startswith('|') for ln in lines):
        body = breaks(head + lines)
    else:   # a plain-text table keeps its columns in a code block
        body = breaks(head) + ['```', *lines, '```']
    block = '\n'.join([begin, '', *body, '', f'load average at end: {load()}  ', '', end])
    text = DOC.read_text(encoding='utf-8') if DOC.is_file() else '# Benchmarks\n'
    if section(text, name) is not None:
        text = re.sub(re.escape(begin) + '.*?' + re.escape(end), lambda _: block, text,
                      flags=re.S)
    else:
        text = text.rstrip() + f'\n\n## {name}\n\n' + block + '\n'
    DOC.write_text(text, encoding='utf-8')
    print(f'wrote the {name} section of {DOC}', file=sys.stderr)


def main(argv: list[str]) -> int:
    """Run bench.<argv[0]> with the other arguments; write its section; return its status."""
    name, args = argv[0], argv[1:]
    before = section(DOC.read_text(encoding='utf-8'), name) if DOC.is_file() else None
    load_start = load()
    child = subprocess.Popen([sys.executable, '-m', f'bench.{name}', *args], cwd=ROOT,
                             stdout=subprocess.PIPE, text=True, bufsize=1,
                             env={**os.environ, 'PYTHONUNBUFFERED': '1'})   # lines as they come
    lines = []
    try:
        for line in child.stdout:
            sys.stdout.write(line)
            sys.stdout.flush()
            lines.append(line.rstrip('\n'))
    except KeyboardInterrupt:
        pass
    rc = child.wait()
    after = section(DOC.read_text(encoding='utf-8'), name) if DOC.is_file() else None
    if rc == 0 and '--no-docs' not in args and after == before:
        while lines and (lines[0].startswith('machine:') or not lines[0].strip()):
            lines.pop(0)   # the header says the machine once
        write_section(name, lines, ' '.join(['./snake bench', name, *args]), load_start)
    if rc == 0 and '--no-docs' not in args:
        write_headline()
    return rc


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
