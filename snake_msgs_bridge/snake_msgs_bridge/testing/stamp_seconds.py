"""
Message stamps as float seconds that keep their nanoseconds (for tests' finite differences).

A stamp of the system clock is about 1.8e9 s: as a float64 it keeps only 2.4e-7 s, so a
velocity from two setpoints 1.6 ms apart is off by up to 3e-4 of itself, far above the
1e-6 a limit check allows. These subtract a whole-second origin in integer nanoseconds first:
what remains (seconds since this process started, for live stamps) keeps 1e-13 s.
"""
from __future__ import annotations

import time

import numpy as np

from ..stamps import time_to_ns

ORIGIN_NS = time.time_ns() // 1_000_000_000 * 1_000_000_000
"""The origin of `seconds`: this process's start, floored to a whole second (ns)."""


def seconds(ns) -> np.ndarray | float:
    """Seconds since ORIGIN_NS of integer nanoseconds `ns` (an int or a sequence of them)."""
    out = (np.asarray(ns, dtype=np.int64) - ORIGIN_NS) * 1e-9
    return float(out) if out.ndim == 0 else out


def stamp_seconds(messages) -> np.ndarray:
    """Seconds since ORIGIN_NS of the header stamps of `messages` (K,)."""
    return seconds([time_to_ns(m.header.stamp) for m in messages])
