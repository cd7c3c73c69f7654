"""report.md and a self-contained report.html (PNGs embedded) for a demo run."""
from __future__ import annotations

import base64
import html
import platform
from pathlib import Path

from snake_msgs_bridge.testing.machine import describe

from .results import PAPER


def _md_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    lines += ['| ' + ' | '.join(r) + ' |' for r in rows]
    return '\n'.join(lines)


def _html_table(header: list[str], rows: list[list[str]]) -> str:
    head = ''.join(f'<th>{html.escape(h)}</th>' for h in header)
    body = ''.join('<tr>' + ''.join(f'<td>{html.escape(c)}</td>' for c in r) + '</tr>' for r in rows)
    return f'<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


TABLE2_HEADER = ['#', 'x (mm)', 'y (mm)', 'z (mm)', 'd (m)', 'φ', 'θ1', 'θ2', 'θ3', 'θ4',
                 'tip speed (mm/s)', 'tip acc. (mm/s²)', 't (s)']


def write_report(out: Path, headline: list[tuple[str, str, str]], sections: list[tuple[str, str, list]],
                 table2: list[list[str]], notes: list[str]) -> tuple[Path, Path]:
    """sections: (title, text, [png paths]). Returns (report.md, report.html)."""
    where = describe(f'{platform.system()} {platform.release()}')
    md = ['# Snake P5R: the paper\'s study, re-run on ROS 2 nodes', '',
          f'Machine: {where}. Paper: {PAPER["machine"]}.', '',
          _md_table(['figure', 'ours', 'paper'], [list(r) for r in headline]), '']
    md += [f'- {n}' for n in notes] + ['']
    page = ["<h1>Snake P5R: the paper's study, re-run on ROS 2 nodes</h1>",
            f'<p>Machine: {html.escape(where)}. Paper: {html.escape(PAPER["machine"])}.</p>',
            _html_table(['figure', 'ours', 'paper'], [list(r) for r in headline]),
            '<ul>' + ''.join(f'<li>{html.escape(n)}</li>' for n in notes) + '</ul>']
    for title, text, pngs in sections:
        md += [f'## {title}', '', text, '']
        page += [f'<h2>{html.escape(title)}</h2>', f'<p>{html.escape(text)}</p>']
        for png in pngs:
            md += [f'![{png.stem}]({png.name})', '']
            data = base64.b64encode(png.read_bytes()).decode()
            page.append(f'<img alt="{html.escape(png.stem)}" src="data:image/png;base64,{data}">')
    md += ['## Trajectory table, n = 20 (the paper\'s Table 2 columns)', '', _md_table(TABLE2_HEADER, table2), '']
    page += ['<h2>Trajectory table, n = 20 (the paper\'s Table 2 columns)</h2>', _html_table(TABLE2_HEADER, table2)]
    md_path, html_path = out / 'report.md', out / 'report.html'
    md_path.write_text('\n'.join(md), encoding='utf-8')
    style = ('body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}'
             'table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;'
             'font-size:13px}img{max-width:100%;display:block;margin:1em 0}')
    html_path.write_text(f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>Snake P5R report</title>'
                         f'<style>{style}</style></head><body>{"".join(page)}</body></html>', encoding='utf-8')
    return md_path, html_path
