"""
Time laws and piecewise joint trajectories (no rclpy).

Every piece moves the joints along a straight joint-space line, q(t) = q0 + dq * s(t), with a
scalar path law s(t) (dimensionless) that starts and ends at rest:

- `Cycloid` (the paper's Eqs. 21-24 corrected, docs/planning.md): tau = t / T,
  s = tau - sin(2 pi tau) / (2 pi), s' = (1 - cos 2 pi tau) / T, s'' = 2 pi sin(2 pi tau) / T^2;
  joint j peaks at speed 2 |dq_j| / T and acceleration 2 pi |dq_j| / T^2.
- `Stop`: from path speed s'_0 (1/s) to rest in T: s' = s'_0 (1 + cos(pi t / T)) / 2, so
  s'' = -s'_0 pi / (2 T) sin(pi t / T) (peak s'_0 pi / (2 T)) and the distance is s'_0 T / 2.

Because each piece stays on its line, a swept check of the line (CollisionWorld.sweep)
covers the motion whatever the law. Times in s, positions in m or rad.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence

import numpy as np
from snake_description.model import RobotModel
from snake_description.types import SampledTrajectory

TWO_PI = 2.0 * math.pi
MIN_SPACING = 2e-9   # s: sample times closer than this collide once rounded to nanoseconds


def cycloid_duration(dq: np.ndarray, velocity_limit: np.ndarray,
                     acceleration_limit: np.ndarray) -> float:
    """
    Return the shortest T (s) of a cycloid moving by dq within the limits; 0 for no motion.

    Every joint stays within its velocity (2 |dq| / T <= v) and acceleration
    (2 pi |dq| / T^2 <= a) limit.
    """
    a = np.abs(np.asarray(dq, dtype=float))
    if not np.any(a > 0):
        return 0.0
    return float(max(np.max(2.0 * a / velocity_limit),
                     np.sqrt(np.max(TWO_PI * a / acceleration_limit))))


def cycloid_durations(dQ: np.ndarray, velocity_limit: np.ndarray,
                      acceleration_limit: np.ndarray) -> np.ndarray:
    """
    Return cycloid_duration of every row of dQ (m, n) as an array (m,) (s), in one pass.

    The same arithmetic per row as `cycloid_duration` (so the same bits), over arrays.
    """
    a = np.abs(np.asarray(dQ, dtype=float))
    T = np.maximum(np.max(2.0 * a / velocity_limit, axis=1),
                   np.sqrt(np.max(TWO_PI * a / acceleration_limit, axis=1)))
    return np.where(np.any(a > 0, axis=1), T, 0.0)


def cycloid_law(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Return s, ds/dtau, d2s/dtau2 of the unit cycloid at tau (clipped to [0, 1]).

    s = tau - sin(2 pi tau) / (2 pi): the law of every `Cycloid` with the time normalised
    by its duration, and smooth's time law over a whole curve.
    """
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    w = TWO_PI * tau
    return tau - np.sin(w) / TWO_PI, 1.0 - np.cos(w), TWO_PI * np.sin(w)


def cycloid_inverse(u: np.ndarray) -> np.ndarray:
    """
    Return tau in [0, 1] with s(tau) = u for the unit cycloid, by bisection to 1e-16.

    s is strictly increasing, so the inverse is unique: when a whole-path cycloid passes the
    curve parameter u (as a share of its duration).
    """
    u = np.asarray(u, dtype=float)
    lo, hi = np.zeros_like(u), np.ones_like(u)
    for _ in range(56):
        mid = 0.5 * (lo + hi)
        below = cycloid_law(mid)[0] < u
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class Cycloid:
    """Rest-to-rest path law from s = 0 to s = 1 in `duration` s."""

    duration: float

    def __call__(self, t: np.ndarray):
        """Return s, ds/dt (1/s), d2s/dt2 (1/s^2) at times t (s) from the law's start."""
        T = self.duration
        s, sd, sdd = cycloid_law(np.asarray(t, dtype=float) / T)
        return s, sd / T, sdd / (T * T)


@dataclass(frozen=True)
class Stop:
    """Deceleration to rest from s = s0 at path speed sd0 (1/s) in `duration` s."""

    s0: float
    sd0: float
    duration: float

    def __call__(self, t: np.ndarray):
        T = self.duration
        t = np.clip(np.asarray(t, dtype=float), 0.0, T)
        w = math.pi * t / T
        s = self.s0 + 0.5 * self.sd0 * (t + T / math.pi * np.sin(w))
        return s, 0.5 * self.sd0 * (1.0 + np.cos(w)), -0.5 * self.sd0 * math.pi / T * np.sin(w)


class LawPiece:
    """
    A path law run over global times [t0, t1 = t0 + duration] (s), entered at `offset`.

    The base of the straight `Piece` and of smooth's `CurvePiece`: a subclass (a frozen
    dataclass) has the fields law (Cycloid or Stop, or any callable returning s, ds/dt and
    d2s/dt2), t0, duration and offset (s, the law's own time at t0).
    """

    @property
    def t1(self) -> float:
        """Return the piece's end time (s, global)."""
        return self.t0 + self.duration

    def law_at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return s, ds/dt (1/s), d2s/dt2 (1/s^2) of the law at global times t (K,) s."""
        s, sd, sdd = self.law(np.asarray(t, dtype=float) - self.t0 + self.offset)
        return np.atleast_1d(s), np.atleast_1d(sd), np.atleast_1d(sdd)


@dataclass(frozen=True)
class Piece(LawPiece):
    """q(t) = q0 + dq * law(t - t0 + offset) for t in [t0, t0 + duration] (global times, s)."""

    q0: np.ndarray
    dq: np.ndarray
    law: object
    t0: float
    duration: float
    offset: float = 0.0

    def evaluate(self, t: np.ndarray):
        """Return q, qd, qdd (K, n) at global times t (K,) s."""
        s, sd, sdd = self.law_at(t)
        return (self.q0 + s[:, None] * self.dq, sd[:, None] * self.dq, sdd[:, None] * self.dq)

    def line(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the joint-space segment this piece actually covers: (start q, end q)."""
        q, _, _ = self.evaluate(np.array([self.t0, self.t1]))
        return q[0], q[1]


class Trajectory:
    """
    Consecutive pieces from t = 0 (s); holds the last position after the end.

    waypoints: the configurations the trajectory stops at (start, every piece end), and
    via_index[k]: the index into waypoints of requested via-point k (others are
    intermediate configurations).
    """

    def __init__(self, joint_names: Sequence[str], start: np.ndarray, pieces: Sequence[Piece]):
        self.joint_names = tuple(joint_names)
        self.start = np.array(start, dtype=float)
        self.pieces = tuple(pieces)
        self._t1 = np.array([p.t1 for p in self.pieces])

    @property
    def duration(self) -> float:
        return float(self._t1[-1]) if self.pieces else 0.0

    @property
    def end(self) -> np.ndarray:
        return self.pieces[-1].line()[1] if self.pieces else self.start.copy()

    def piece_at(self, t: float) -> int | None:
        """Index of the piece running at time t (s), None before 0 or after the end."""
        if not self.pieces or t < 0.0 or t > self._t1[-1]:
            return None
        return int(min(np.searchsorted(self._t1, t, side='left'), len(self.pieces) - 1))

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Return q, qd, qdd (K, n) at times t (K,) s.

        Before 0 the start, after the end the end, at rest.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        n = self.start.size
        q = np.tile(self.end, (t.size, 1))
        q[t <= 0.0] = self.start
        qd, qdd = np.zeros((t.size, n)), np.zeros((t.size, n))
        if not self.pieces:
            return q, qd, qdd
        idx = np.minimum(np.searchsorted(self._t1, t, side='left'), len(self.pieces) - 1)
        inside = (t > 0.0) & (t <= self._t1[-1])
        for i in np.unique(idx[inside]):
            sel = inside & (idx == i)
            q[sel], qd[sel], qdd[sel] = self.pieces[i].evaluate(t[sel])
        return q, qd, qdd

    def sample(self, dt: float) -> SampledTrajectory:
        """
        Return samples every dt s from 0, plus every piece boundary and the end.

        Times closer than MIN_SPACING are merged.
        """
        if dt <= 0:
            raise ValueError(f'dt must be positive, got {dt}')
        T = self.duration
        t = np.arange(0.0, T, dt) if T > 0 else np.zeros(1)
        t = np.unique(np.concatenate([t, [0.0], self._t1 if self.pieces else [], [T]]))
        # times within MIN_SPACING of the next one would round onto the same nanosecond in a
        # message: keep the later one (so the end T stays)
        t = t[np.append(np.diff(t) >= MIN_SPACING, True)]
        q, qd, qdd = self.evaluate(t)
        return SampledTrajectory(self.joint_names, t, q, qd, qdd)

    def stop_at(self, t: float, model: RobotModel) -> 'Trajectory':
        """
        Return a trajectory from time t (re-based to 0) that brings the motion to rest.

        Within the acceleration limits, without leaving the current piece's line: the rest
        of the current piece if it is already decelerating (a cycloid past its middle, or a
        stop), else a `Stop` law with the largest deceleration the limits allow. Position
        and velocity at its start equal this trajectory's at t.
        """
        i = self.piece_at(t)
        if i is None:
            q, _, _ = self.evaluate(np.array([t]))
            return Trajectory(self.joint_names, q[0], [])
        p = self.pieces[i]
        local = t - p.t0 + p.offset
        s, sd, _ = p.law(np.array([local]))
        s, sd = float(s[0]), float(sd[0])
        q_now = p.q0 + s * p.dq
        decelerating = isinstance(p.law, Stop) or local >= 0.5 * p.law.duration
        if p.t1 - t < MIN_SPACING:   # at the piece's end: already at rest
            return Trajectory(self.joint_names, p.line()[1], [])
        if decelerating:
            rest = Piece(p.q0, p.dq, p.law, 0.0, p.t1 - t, local)
            return Trajectory(self.joint_names, q_now, [rest])
        moving = np.abs(p.dq) > 0
        if sd <= 0.0 or not np.any(moving):
            return Trajectory(self.joint_names, q_now, [])
        sdd_max = float(np.min(model.acceleration_limit[moving] / np.abs(p.dq[moving])))
        T = sd * math.pi / (2.0 * sdd_max)
        return Trajectory(self.joint_names, q_now, [Piece(p.q0, p.dq, Stop(s, sd, T), 0.0, T)])

    def marks(self) -> np.ndarray:
        """Return the times (s) a sampling must hold: 0, the end and every piece boundary."""
        return np.concatenate([[0.0, self.duration], [p.t1 for p in self.pieces], np.empty(0)])

    def is_clear_from(self, world, t: float) -> bool:
        """
        Whether the rest of the motion from time t (s) keeps world.margin (m).

        world: a CollisionWorld. Each piece stays on its straight joint-space line, so the
        line sweeps (CollisionWorld.sweep_many) from the current configuration prove it.
        """
        i = self.piece_at(t)
        if i is None:
            return True
        q_now = self.evaluate(np.array([t]))[0][0]
        lines = [(q_now, self.pieces[i].line()[1])] + [p.line() for p in self.pieces[i + 1:]]
        return all(r.ok for r in world.sweep_many(lines))

    def then(self, other: 'Trajectory') -> 'Trajectory':
        """Return this trajectory followed by `other` (which must start where this one ends)."""
        shift = self.duration
        moved = [Piece(p.q0, p.dq, p.law, p.t0 + shift, p.duration, p.offset)
                 for p in other.pieces]
        return Trajectory(self.joint_names, self.start, list(self.pieces) + moved)


def cycloid_trajectory(model: RobotModel, waypoints: np.ndarray,
                       speed_scale: float = 1.0) -> Trajectory:
    """
    Return rest-to-rest cycloids through the configurations `waypoints` (m, n).

    Each segment is the shortest that keeps every joint within speed_scale * its velocity
    and acceleration limits (segments without motion are skipped).
    """
    if not 0.0 < speed_scale <= 1.0:
        raise ValueError(f'speed_scale must be in (0, 1], got {speed_scale}')
    W = np.asarray(waypoints, dtype=float)
    v, a = speed_scale * model.velocity_limit, speed_scale * model.acceleration_limit
    pieces, t = [], 0.0
    dQ = W[1:] - W[:-1]
    for q0, dq, T in zip(W[:-1], dQ, cycloid_durations(dQ, v, a).tolist()):
        if T <= 0.0:
            continue
        pieces.append(Piece(q0.copy(), dq.copy(), Cycloid(T), t, T))
        t += T
    return Trajectory(model.joint_names, W[0], pieces)
