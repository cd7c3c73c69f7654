"""
Master-device input of teleoperation (no rclpy): clutch, motion scaling, tremor filter.

A master handle streams its position m(t) (m, its axes taken as base_link's). While the
clutch is engaged the tip goal is

    goal = tip_at_engage + motion_scale * (y(t) - y_at_engage)

where y is m low-passed by a first-order (exponential) filter with cut-off f_c (Hz):

    y_k = y_{k-1} + alpha_k (m_k - y_{k-1}),   alpha_k = 1 - exp(-2 pi f_c dt_k)

dt_k being the time between samples (s; so the filter is the same at any input rate). At
f_c = 4 Hz physiological tremor (8-12 Hz) is attenuated 2.2-3.2x (a first-order response,
|H| = 1 / sqrt(1 + (f / f_c)^2)) and a steady hand motion lags by 1 / (2 pi f_c) = 40 ms.
On every engage the offset is taken anew (y and its anchor restart at the current sample),
so engaging never moves the goal; while released the master moves freely and nothing
follows.
"""
from __future__ import annotations

import math

import numpy as np

_MAX_FILTER_DT = 0.1   # s: a gap longer than this restarts the filter at the new sample


class MasterInput:
    """Clutch + scaling + tremor filter of one master device (positions in m, times in ns)."""

    def __init__(self, motion_scale: float, cutoff_hz: float):
        self.motion_scale, self.cutoff_hz = float(motion_scale), float(cutoff_hz)
        self.engaged = False
        self._y: np.ndarray | None = None          # filtered master position
        self._t: int | None = None
        self._master_anchor: np.ndarray | None = None
        self._tip_anchor: np.ndarray | None = None
        self.last_sample_ns: int | None = None

    def set_clutch(self, engaged: bool) -> None:
        """
        Engage (True) or release (False).

        Engaging re-takes the offset at the next sample.
        """
        engaged = bool(engaged)
        if engaged != self.engaged:
            self.engaged = engaged
            self._master_anchor = self._tip_anchor = None

    def release_offset(self) -> None:
        """
        Forget the offset (e.g.

        after a timeout): the next sample re-takes it, no jump.
        """
        self._master_anchor = self._tip_anchor = None

    def filtered(self, m: np.ndarray, t_ns: int) -> np.ndarray:
        """Feed one raw sample (3,) m; returns the filtered position."""
        m = np.asarray(m, float)
        gap = None if self._t is None else (t_ns - self._t) * 1e-9
        if self._y is None or gap is None or not 0.0 <= gap <= _MAX_FILTER_DT:
            self._y = m.copy()
        else:
            dt = (t_ns - self._t) * 1e-9
            alpha = 1.0 - math.exp(-2.0 * math.pi * self.cutoff_hz * dt)
            self._y = self._y + alpha * (m - self._y)
        self._t = int(t_ns)
        self.last_sample_ns = int(t_ns)
        return self._y

    def goal(self, m: np.ndarray, t_ns: int, tip: np.ndarray) -> np.ndarray | None:
        """
        Map a raw sample to the tip's goal position (3,) m, or None while released.

        `tip` is where the tip is now (the anchor of a fresh offset).
        """
        if self._master_anchor is None:
            self._y = None                         # restart the filter: no lag from before
        y = self.filtered(m, t_ns)
        if not self.engaged:
            return None
        if self._master_anchor is None:
            self._master_anchor, self._tip_anchor = y.copy(), np.asarray(tip, float).copy()
        return self._tip_anchor + self.motion_scale * (y - self._master_anchor)
