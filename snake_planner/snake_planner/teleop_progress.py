"""
Progress of teleoperation over a sliding window (no rclpy).

Per grid cycle: the commanded progress (m of tip motion the command asked for in that cycle)
and the actual progress (m made towards it); the tip is `stalled` when, over STALL_WINDOW s,
it made less than STALL_RATIO of the commanded progress (then the core reports `singular` or
`stalled`, never `ok`). Times in ns.
"""
from __future__ import annotations

from collections import deque

STALL_WINDOW = 0.2         # s: progress is judged over this window
STALL_RATIO = 0.1          # below this fraction of the commanded progress: singular / stalled


class ProgressWindow:
    """The (time, commanded, actual) progress of the last STALL_WINDOW s of cycles."""

    def __init__(self):
        self.times: deque = deque()
        self.wanted: deque = deque()
        self.actual: deque = deque()

    def clear(self) -> None:
        """Forget every cycle (a new motion, or nothing commanded)."""
        self.times.clear()
        self.wanted.clear()
        self.actual.clear()

    def add(self, t_ns: int, wanted: float, actual: float) -> None:
        """Add one cycle at t_ns: its commanded and actual progress (m); drop the too old."""
        self.times.append(t_ns)
        self.wanted.append(wanted)
        self.actual.append(actual)
        times = self.times
        while times and (t_ns - times[0]) * 1e-9 > STALL_WINDOW + 1e-9:
            times.popleft()
            self.wanted.popleft()
            self.actual.popleft()

    def stalled(self, dt: float) -> bool:
        """Tell whether the tip made < STALL_RATIO of the commanded progress (dt: period, s)."""
        times = self.times
        if len(times) < 2 or (times[-1] - times[0]) * 1e-9 < STALL_WINDOW - 1.5 * dt:
            return False
        wanted = sum(self.wanted)
        return wanted > 0.0 and sum(self.actual) < STALL_RATIO * wanted
