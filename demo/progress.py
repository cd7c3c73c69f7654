"""
Progress output for the demo.

One line per phase, a bar for long phases (stderr-safe, works in a terminal and in a CI log).
"""
from __future__ import annotations

import sys
import time


class Phase:
    """
    `with Phase('IK on the circle', total=100) as p.

    ... p.step()` prints a line when it starts, a bar while it runs (in a terminal) and a closing
    line with its duration.
    """

    def __init__(self, title: str, total: int | None = None, stream=sys.stdout):
        self.title, self.total, self.done, self.stream = title, total, 0, stream
        self._tty = stream.isatty()
        self._last = 0.0

    def __enter__(self) -> 'Phase':
        self.t0 = time.monotonic()
        self.stream.write(f'[demo] {self.title} ...\n')
        self.stream.flush()
        return self

    def step(self, n: int = 1) -> None:
        self.done += n
        now = time.monotonic()
        if self.total and self._tty and (now - self._last > 0.1 or self.done >= self.total):
            self._last = now
            width = 30
            filled = int(width * self.done / self.total)
            self.stream.write(f'\r       [{"#" * filled}{"." * (width - filled)}] '
                              f'{self.done}/{self.total}')
            self.stream.flush()

    def note(self, text: str) -> None:
        if self._tty and self.total:
            self.stream.write('\n')
        self.stream.write(f'       {text}\n')
        self.stream.flush()

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._tty and self.total:
            self.stream.write('\n')
        status = 'done' if exc_type is None else f'FAILED ({exc_type.__name__}: {exc})'
        self.stream.write(f'[demo] {self.title}: {status} in {time.monotonic() - self.t0:.1f} s\n')
        self.stream.flush()
