"""
The chain's numbers, read once from a RobotModel, and the input checks every entry uses.

`GeometricChain.of_model(model)` checks that the model is a prismatic + plane + four equal
parallel bends chain (the ROBOT.md DH layout) and keeps what the construction needs as
plain floats, plus `vector`, the same numbers as one flat tuple for the scalar kernels
(indices in construction.py). No rclpy.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Sequence

import numpy as np

from . import construction as K
from .errors import UnreachableError

__all__ = ['GeometricChain', 'default_weights', 'check_target', 'check_insertion',
           'insertion_grid']


@dataclass(frozen=True)
class GeometricChain:
    """
    What the construction needs from the model, as plain floats (checked to fit it).

    z0: d of joint 1 at q1 = 0 (m); a2: length of link 2 (m); L: each bend link (m);
    d_lo, d_hi: insertion range (m); phi_lo, phi_hi: plane-angle limits (rad, DH angle);
    off: DH theta offsets of joints 2..6 (joint value = DH angle - offset);
    bend_lo, bend_hi: (4,) bend limits as DH angles (rad); core_radius: the least distance
    from P_R2 the folded bend chain reaches within limits (m); home: the zero pose clipped
    to the limits; lower, upper: the joint limits (6,); vector: the kernels' flat tuple.
    """

    z0: float
    a2: float
    L: float
    d_lo: float
    d_hi: float
    phi_lo: float
    phi_hi: float
    off: tuple
    bend_lo: tuple
    bend_hi: tuple
    core_radius: float
    home: tuple = field(repr=False)
    lower: np.ndarray = field(repr=False)
    upper: np.ndarray = field(repr=False)
    vector: tuple = field(repr=False, default=())

    @property
    def reach(self) -> float:
        """Return the four bend links' length 4 L (m)."""
        return 4.0 * self.L

    @classmethod
    def of_model(cls, model) -> 'GeometricChain':
        """Return the chain of a RobotModel; ValueError if it is not the ROBOT.md layout."""
        types = tuple(model.joint_types)
        if types != ('prismatic',) + ('revolute',) * 5:
            raise ValueError(f'geometric IK needs a prismatic joint and five revolute joints, '
                             f'got {types}')
        a, d, alpha, theta = (np.asarray(v, dtype=float) for v in
                              (model.dh_a, model.dh_d, model.dh_alpha, model.dh_theta))
        ll = float(a[2])
        if not (abs(a[0]) < 1e-15 and abs(alpha[0]) < 1e-15 and abs(theta[0]) < 1e-15
                and abs(alpha[1] - math.pi / 2) < 1e-12 and np.all(np.abs(alpha[2:]) < 1e-12)
                and np.all(np.abs(d[1:]) < 1e-15) and np.all(np.abs(a[2:] - ll) < 1e-15)
                and ll > 0):
            raise ValueError('geometric IK needs the ROBOT.md DH layout: a1 = 0, alpha2 = pi/2, '
                             'four equal bend links with alpha = 0 and d = 0')
        lo, hi = np.asarray(model.lower, float), np.asarray(model.upper, float)
        off = tuple(float(t) for t in theta[1:])
        bend_lo = tuple(float(lo[k] + theta[k]) for k in range(2, 6))
        bend_hi = tuple(float(hi[k] + theta[k]) for k in range(2, 6))
        core = core_radius(ll, bend_lo[1:], bend_hi[1:])
        z0, a2 = float(d[0]), float(a[1])
        phi_lo, phi_hi = float(lo[1] + theta[1]), float(hi[1] + theta[1])
        vector = ((z0, a2, ll, float(lo[0]), float(hi[0]), phi_lo, phi_hi) + off + bend_lo
                  + bend_hi + (core, 4.0 * ll))
        assert len(vector) == K.VECTOR_SIZE
        return cls(z0=z0, a2=a2, L=ll, d_lo=float(lo[0]), d_hi=float(hi[0]), phi_lo=phi_lo,
                   phi_hi=phi_hi, off=off, bend_lo=bend_lo, bend_hi=bend_hi, core_radius=core,
                   home=tuple(float(v) for v in np.clip(np.zeros(6), lo, hi)),
                   lower=lo.copy(), upper=hi.copy(), vector=vector)


def core_radius(ll: float, lo: Sequence[float], hi: Sequence[float]) -> float:
    """
    Return the least distance from P_R2 the folded bend chain reaches (m).

    Least |tip - P_R2| (m) of four links of length ll whose last three turning angles
    stay in [lo, hi] (theta_1 only rotates the chain). Zero when the chain can fold onto
    P_R2. A 61^3 grid, then a pattern search inside the box.
    """
    g = [np.linspace(lo[k], hi[k], 61) for k in range(3)]
    t2, t3, t4 = np.meshgrid(*g, indexing='ij')

    def dist(t2, t3, t4):
        c1 = t2
        c2 = t2 + t3
        c3 = c2 + t4
        x = 1 + np.cos(c1) + np.cos(c2) + np.cos(c3)
        y = np.sin(c1) + np.sin(c2) + np.sin(c3)
        return ll * np.hypot(x, y)

    v = dist(t2, t3, t4)
    k = np.unravel_index(np.argmin(v), v.shape)
    best = np.array([t2[k], t3[k], t4[k]])
    step = np.array([(hi[j] - lo[j]) / 60 for j in range(3)])
    for _ in range(40):
        improved = False
        for j in range(3):
            for sgn in (1, -1):
                cand = best.copy()
                cand[j] = min(max(cand[j] + sgn * step[j], lo[j]), hi[j])
                if dist(*cand) < dist(*best):
                    best, improved = cand, True
        if not improved:
            step /= 2
    r = float(dist(*best))
    return 0.0 if r < 1e-9 else r


def default_weights(model) -> np.ndarray:
    """
    Return the default joint-distance weights 1 / v_max^2 (s^2 per unit^2).

    Default joint-distance weights: 1 / v_max^2 per joint, so that the weighted distance
    sum_k w_k (q_k - seed_k)^2 is the squared time each joint needs at full speed (s^2).
    """
    return 1.0 / np.asarray(model.velocity_limit, dtype=float) ** 2


def check_target(target) -> tuple[float, float, float]:
    """(x, y, z) floats (m) of a target; UnreachableError 'bad_shape' or 'non_finite'."""
    if type(target) in (tuple, list) and len(target) == 3:
        try:
            x, y, z = float(target[0]), float(target[1]), float(target[2])
        except (TypeError, ValueError):
            raise UnreachableError('bad_shape',
                                   f'target {target!r} is not a 3-vector of numbers') from None
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            raise UnreachableError('non_finite',
                                   f'target {[x, y, z]} has NaN or infinite coordinates')
        return x, y, z
    if isinstance(target, np.ndarray) and target.shape == (3,) and target.dtype.kind in 'fiu':
        return check_target(target.tolist())
    try:
        p = np.asarray(target, dtype=float)
    except (TypeError, ValueError):
        raise UnreachableError('bad_shape',
                               f'target {target!r} is not a 3-vector of numbers') from None
    if p.shape != (3,):
        raise UnreachableError('bad_shape', f'target must be a 3-vector (x, y, z) in metres; '
                                            f'got shape {p.shape}')
    x, y, z = float(p[0]), float(p[1]), float(p[2])
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise UnreachableError('non_finite', f'target {[x, y, z]} has NaN or infinite coordinates')
    return x, y, z


def check_insertion(ch: GeometricChain, insertion) -> float | None:
    """None (free) or the held insertion (m) clipped onto its range; ValueError outside it."""
    if insertion is None:
        return None
    d = float(insertion)
    if not math.isfinite(d) or d < ch.d_lo - 1e-15 or d > ch.d_hi + 1e-15:
        raise ValueError(f'insertion {d!r} m is outside its range [{ch.d_lo}, {ch.d_hi}] m')
    return min(max(d, ch.d_lo), ch.d_hi)


def insertion_grid(ch: GeometricChain, n: int = 5) -> tuple[float, ...]:
    """Return n equally spaced insertions over the range (m)."""
    if ch.d_hi - ch.d_lo <= 0:
        return (ch.d_lo,)
    return tuple(float(v) for v in np.linspace(ch.d_lo, ch.d_hi, n))
