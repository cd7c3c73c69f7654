"""
Clearance verification of a smooth curve by straight chord sweeps (no rclpy).

The curve is cut at every knot and then into equal steps per knot interval so that the
curve deviates from the straight joint-space chord between consecutive samples by at most
e_j = max|q''_j| h^2 / 8 (max |q''_j| on an interval of one cubic piece is at one of its
ends). No link point of the curve's configuration is farther than sum_j w_j e_j =
CollisionWorld.displacement_bound(e) (m, base_link) from the same point at the chord's
configuration, so every chord is swept (CollisionWorld.sweep, proven between samples) with
the margin raised by the deviation bound `deviation_m`; the whole curve then keeps
clearance >= margin. Distances in m, in base_link.
"""
from __future__ import annotations

import math

import numpy as np

from .curve import Curve
from .errors import SmoothError
from ..collision import CollisionWorld, link_label


def chord_parameters(world: CollisionWorld, curve: Curve, deviation_m: float) -> np.ndarray:
    """
    Return curve parameters (increasing, every knot included) for chords within deviation_m.

    Between consecutive ones the curve's configurations stay within deviation_m (m, any
    link point, base_link) of the straight joint-space chord:
    sum_j w_j max|q''_j| h^2 / 8 <= deviation_m per step h.
    """
    k = curve.knots
    d2 = np.abs(curve(k, 2))
    bend = np.array([world.displacement_bound(np.maximum(d2[i], d2[i + 1]))
                     for i in range(k.size - 1)])
    h = np.diff(k)
    steps = np.maximum(1, np.ceil(h * np.sqrt(bend / (8.0 * deviation_m)))).astype(int)
    parts = [np.linspace(k[i], k[i + 1], steps[i] + 1)[:-1] for i in range(k.size - 1)]
    return np.concatenate(parts + [[1.0]])


def deviation_bound(world: CollisionWorld, fraction: float) -> float:
    """Return the chord deviation bound (m): fraction * margin (* link_radius if margin is 0)."""
    return fraction * (world.margin if world.margin > 0 else world.link_radius)


def strict_world(world: CollisionWorld, deviation: float) -> CollisionWorld:
    """Return the same obstacles with the margin raised by `deviation` m, for chord sweeps."""
    return CollisionWorld(world.model, world.obstacles, margin=world.margin + deviation,
                          link_radius=world.link_radius)


def verify(world: CollisionWorld, curve: Curve, deviation_fraction: float = 0.1):
    """
    Prove that the whole curve keeps clearance >= world.margin (m).

    Returns (min exact clearance at the curve samples (m), link, obstacle, u, deviation_m,
    chords, sweep samples); raises SmoothError('collision') at the first chord that fails.
    deviation_m = deviation_fraction * margin (or * link_radius when the margin is 0).
    """
    deviation = deviation_bound(world, deviation_fraction)
    u = chord_parameters(world, curve, deviation)
    Q = curve(u)
    if not world.obstacles:
        return math.inf, -1, -1, 0.0, deviation, u.size - 1, 0
    sweeps = strict_world(world, deviation).sweep_many(list(zip(Q[:-1], Q[1:])))
    for i, s in enumerate(sweeps):
        if not s.ok:
            where = u[i] + s.s * (u[i + 1] - u[i])
            label = world.obstacles[s.obstacle].label if s.obstacle >= 0 else ''
            raise SmoothError(
                'collision',
                f'the smooth curve near u = {where:.4f} comes within {s.distance * 1e3:.2f} mm '
                f'of obstacle {label} ({link_label(s.link)}); needed '
                f'{world.margin * 1e3:.2f} mm + {deviation * 1e3:.3f} mm deviation',
                u=where, interval=curve.interval(where), link=link_label(s.link),
                obstacle=label, distance_m=s.distance)
    c = world.clearance(Q)
    i = int(np.argmin(c.distance))
    return (float(c.distance[i]), int(c.link[i]), int(c.obstacle[i]), float(u[i]), deviation,
            u.size - 1, int(sum(s.samples for s in sweeps)))


def is_clear_between(world: CollisionWorld, curve: Curve, u_from: float, u_to: float,
                     deviation_fraction: float = 0.1) -> bool:
    """
    Whether the curve from u_from to u_to provably keeps world.margin (m).

    The chord sweeps of `verify`, restricted to that part of the curve.
    """
    deviation = deviation_bound(world, deviation_fraction)
    u = chord_parameters(world, curve, deviation)
    u = np.concatenate([[u_from], u[(u > u_from) & (u < u_to)], [u_to]])
    Q = curve(u)
    return all(s.ok for s in strict_world(world, deviation).sweep_many(list(zip(Q[:-1], Q[1:]))))
