"""
Monotone piecewise-cubic (PCHIP) interpolation of joint vectors in numpy (no rclpy, no scipy).

The same arithmetic, operation for operation, as scipy.interpolate.PchipInterpolator (axis
0, extrapolation clamped by the caller): Fritsch-Carlson derivatives with the weighted
harmonic mean inside and the shape-preserving three-point estimate at both ends, Hermite
cubics per interval, evaluated as scipy's PPoly does. test_pchip.py requires bit-equal values
against scipy on random, flat, sign-changing, repeated-value and signed-zero data.

Why not scipy: teleop_node needs one interpolant (teleop_guide.Guide), and importing
scipy.interpolate costs 0.85 CPU-s at every node start (scipy.special, scipy.optimize,
scipy.linalg behind it), or the same stall in the first control cycle that plans a guide
if imported there.
"""
from __future__ import annotations

import numpy as np


def _end_slope(h0, h1, m0: np.ndarray, m1: np.ndarray) -> np.ndarray:
    """Return the one-sided three-point end derivative, kept in the shape of the data."""
    d = ((2 * h0 + h1) * m0 - h0 * m1) / (h0 + h1)
    flip = np.sign(d) != np.sign(m0)
    steep = (np.sign(m0) != np.sign(m1)) & (np.abs(d) > 3. * np.abs(m0))
    d[flip] = 0.
    d[~flip & steep] = 3. * m0[~flip & steep]
    return d


def derivatives(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Return the PCHIP derivatives dy/dx at the knots x (m,) of the values y (m, n)."""
    xv = x[:, None]
    hk = xv[1:] - xv[:-1]
    mk = (y[1:] - y[:-1]) / hk
    if y.shape[0] == 2:
        return np.stack([mk[0], mk[0]])
    smk = np.sign(mk)
    flat = (smk[1:] != smk[:-1]) | (mk[1:] == 0) | (mk[:-1] == 0)
    w1 = 2 * hk[1:] + hk[:-1]
    w2 = hk[1:] + 2 * hk[:-1]
    with np.errstate(divide='ignore', invalid='ignore'):
        whmean = (w1 / mk[:-1] + w2 / mk[1:]) / (w1 + w2)
    dk = np.zeros_like(y)
    dk[1:-1][~flat] = 1.0 / whmean[~flat]
    dk[0] = _end_slope(hk[0], hk[1], mk[0], mk[1])
    dk[-1] = _end_slope(hk[-1], hk[-2], mk[-1], mk[-2])
    return dk


class Pchip:
    """
    The PCHIP interpolant through y (m, n) at strictly increasing x (m,), m >= 2.

    Called with a scalar x it returns (n,), with (K,) it returns (K, n). Outside [x_0, x_m-1]
    the end cubics extend (callers clamp first).
    """

    def __init__(self, x, y):
        self.x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if self.x.ndim != 1 or self.x.size < 2 or y.shape[:1] != self.x.shape or y.ndim != 2:
            raise ValueError(f'Pchip needs knots (m,), m >= 2, and values (m, n); got '
                             f'{self.x.shape} and {y.shape}')
        if not np.all(np.diff(self.x) > 0.0):
            raise ValueError('Pchip needs strictly increasing knots')
        dydx = derivatives(self.x, y)
        dx = np.diff(self.x)[:, None]
        slope = np.diff(y, axis=0) / dx
        t = (dydx[:-1] + dydx[1:] - 2 * slope) / dx
        #: (4, m-1, n) power-basis coefficients per interval, highest power first (as PPoly)
        self.c = np.stack((t / dx, (slope - dydx[:-1]) / dx - t, dydx[:-1], y[:-1]))

    def __call__(self, x) -> np.ndarray:
        """Return the interpolant at x (scalar or (K,)): (n,) or (K, n)."""
        x = np.asarray(x, dtype=float)
        i = np.clip(np.searchsorted(self.x, x, side='right') - 1, 0, self.x.size - 2)
        s = (x - self.x[i])[..., None]
        c = self.c[:, i]
        s2 = s * s
        return ((0.0 + c[3] + c[2] * s) + c[1] * s2) + c[0] * (s2 * s)
