"""
Unreachable targets: which reason, how far from the workspace, the nearest reachable point.

Called only after the family and the DLS fallback found nothing. 'out_of_reach' is exact
(the stretched chain from the nearest P_R2); 'inside_core' and 'joint_limits' carry the
nearest point a clamped DLS local search finds (jacobian.nearest_reachable). No rclpy.
"""
from __future__ import annotations

import numpy as np

from . import construction as K
from .chain import GeometricChain
from .errors import UnreachableError
from .jacobian import nearest_reachable

__all__ = ['nearest_outside', 'min_chord', 'classify_unreachable']


def nearest_outside(ch: GeometricChain, x: float, y: float, z: float, held: float | None = None):
    """
    Return the distance, nearest point and q for a target beyond reach.

    (distance m, nearest point (3,), q (6,)) for a target beyond 4L of every P_R2: the
    stretched chain pointing at it from the nearest P_R2 (branch +1, insertion clipped to
    the target height, or held).
    """
    cv = ch.vector
    d = held if held is not None else min(max(z - ch.z0, ch.d_lo), ch.d_hi)
    phi = 0.0
    if x or y:
        ok, p = K.phi_of(cv, x, y, 1, 0.0)
        phi = p if ok else 0.0
    D, gamma, cr, cz = K.chord(cv, x, y, z, 1, d)
    q = np.array(K.joint_values(cv, d, phi, gamma, 0.0, 0.0, 0.0))
    p = np.array(K.tip(cv, *q.tolist()))
    return float(np.linalg.norm(p - np.array([x, y, z]))), p, q


def min_chord(ch: GeometricChain, x: float, y: float, z: float,
              held: float | None = None) -> float:
    """Return the shortest chord (m): branch +1 at the insertion nearest the target height."""
    d = held if held is not None else min(max(z - ch.z0, ch.d_lo), ch.d_hi)
    return K.chord(ch.vector, x, y, z, 1, d)[0]


def _shown(x, y, z) -> list:
    """Return the target as a message shows it: to the nm (no 5e-324 of an axis nudge)."""
    return [round(float(v), 9) + 0.0 for v in (x, y, z)]


def classify_unreachable(model, ch: GeometricChain, x, y, z, seed_q, held=None,
                         cloud=None, compiled: bool = True) -> UnreachableError:
    """
    Return the UnreachableError of a target no in-limit member reaches.

    The error for a target that no in-limit family member reaches (after the DLS fallback
    failed too): out of reach, inside the core, or blocked by the joint limits.
    """
    Dmin = min_chord(ch, x, y, z, held)
    if Dmin > ch.reach:
        dist, p, q = nearest_outside(ch, x, y, z, held)
        return UnreachableError(
            'out_of_reach',
            f'target {_shown(x, y, z)} is '
            f'{dist * 1e3:.3f} mm beyond the workspace: {Dmin * 1e3:.3f} mm '
            f'from the nearest P_R2, the four bend links reach {ch.reach * 1e3:.3f} mm',
            dist, p, q)
    p, q = nearest_reachable(model, np.array([x, y, z]), seed_q, insertion=held, chain=ch,
                             cloud=cloud, compiled=compiled)
    dist = float(np.linalg.norm(p - np.array([x, y, z])))
    ds = (held,) if held is not None else (ch.d_lo, ch.d_hi)
    Dmax = max(K.chord(ch.vector, x, y, z, b, d)[0] for b in (1, -1) for d in ds)
    if ch.core_radius > 0 and Dmax < ch.core_radius:
        return UnreachableError(
            'inside_core',
            f'target {_shown(x, y, z)} is '
            f'{Dmax * 1e3:.3f} mm from P_R2, inside the unreachable core of '
            f'radius {ch.core_radius * 1e3:.3f} mm (the bend limits stop the chain folding '
            f'closer); nearest reachable point {dist * 1e3:.3f} mm away', dist, p, q)
    return UnreachableError(
        'joint_limits',
        f'target {_shown(x, y, z)} is within reach but every configuration reaching it '
        'violates a joint '
        f'limit; nearest reachable point {dist * 1e3:.3f} mm away', dist, p, q)
