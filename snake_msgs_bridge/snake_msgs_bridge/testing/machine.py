"""The machine a measurement ran on, in one line (the benchmarks and the demo report print it)."""
from __future__ import annotations

import os
from pathlib import Path
import platform


def cpu_model() -> str:
    """Return the CPU's model name from /proc/cpuinfo (else what `platform` knows)."""
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or 'unknown CPU'


def describe(*extras: str) -> str:
    """Return '<CPU model>, <n> cores, Python <version>' and `extras` (e.g. library versions)."""
    return ', '.join([cpu_model(), f'{os.cpu_count()} cores',
                      f'Python {platform.python_version()}', *extras])
