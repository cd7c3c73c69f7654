"""
Motions planner_node streams from: the `Motion` protocol, SmoothTrajectory and Chain (no rclpy).

A motion has joint_names, duration, start, end, evaluate, sample, stop_at, marks and
is_clear_from (the `Motion` protocol). Three classes implement it: timing.Trajectory
(straight pieces, at rest at every piece end), SmoothTrajectory (one curve, u(t) along
CurvePieces) and Chain (one motion after another: a pre-empting or stopping prefix followed
by a new motion). The straight pieces of timing.Trajectory cannot carry a curve without
stopping at every corner, so no conversion to one is offered; `then(a, b)` joins any two
motions. A smooth motion's stop (SmoothTrajectory.stop_at) is a timing.Stop law on u, so
it stays on the verified curve. Times in s, positions in m (insertion) or rad,
configurations ordered as model.joint_names. docs/planning.md describes the method.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Protocol, Sequence

import numpy as np
from snake_description.model import RobotModel
from snake_description.types import SampledTrajectory

from .clearance import is_clear_between
from .curve import Curve
from .sampling import sampled
from ..collision import CollisionWorld
from ..timing import Cycloid, cycloid_inverse, LawPiece, Stop, Trajectory


class Motion(Protocol):
    """What planner_node streams: a joint motion from t = 0 to `duration` (s)."""

    joint_names: tuple[str, ...]

    @property
    def duration(self) -> float:
        """Return the time (s) from the start to rest at the end."""

    @property
    def start(self) -> np.ndarray:
        """Return the configuration (n,) at t = 0."""

    @property
    def end(self) -> np.ndarray:
        """Return the configuration (n,) at rest at the end."""

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return q, qd, qdd (K, n) at times t (K,) s (at rest before 0 and after the end)."""

    def sample(self, dt: float) -> SampledTrajectory:
        """Return samples every dt s from 0, plus every mark and the end."""

    def stop_at(self, t: float, model: RobotModel) -> 'Motion':
        """Return a motion from t (re-based to 0) to rest within the limits (with `pieces`)."""

    def marks(self) -> np.ndarray:
        """Return the times (s) a sampling must hold (0, the end, piece boundaries, vias)."""

    def is_clear_from(self, world: CollisionWorld, t: float) -> bool:
        """Whether the rest of the motion from time t (s) provably keeps world.margin."""


@dataclass(frozen=True)
class CurvePiece(LawPiece):
    """
    u(t) = law(t - t0 + offset) for t in [t0, t0 + duration] (global times, s).

    law: a timing.Cycloid (the whole-path law) or timing.Stop; law_at(t) returns u, du/dt
    (1/s) and d2u/dt2 (1/s^2), exactly as timing.Piece uses them for its straight lines.
    """

    law: object
    t0: float
    duration: float
    offset: float = 0.0


class SmoothTrajectory:
    """
    q(t) = curve(u(t)) along consecutive CurvePieces from t = 0 (s).

    Before 0 the start, after the end the end, at rest. via_times (m,): for the whole-path
    motion (`whole`), when each waypoint of the curve is passed (s); empty for stops.
    """

    def __init__(self, joint_names: Sequence[str], curve: Curve, pieces: Sequence[CurvePiece],
                 via_times: np.ndarray = np.empty(0)):
        if not pieces:
            raise ValueError('a SmoothTrajectory needs at least one piece')
        self.joint_names = tuple(joint_names)
        self.curve = curve
        self.pieces = tuple(pieces)
        self.via_times = np.array(via_times, dtype=float)
        self._t1 = np.array([p.t1 for p in self.pieces])
        self._u0 = float(self.pieces[0].law_at(np.array([self.pieces[0].t0]))[0][0])
        self._u1 = float(self.pieces[-1].law_at(np.array([self.pieces[-1].t1]))[0][0])

    @classmethod
    def whole(cls, joint_names: Sequence[str], curve: Curve,
              duration: float) -> 'SmoothTrajectory':
        """Return the whole curve under one cycloid of `duration` s: u(t) = s(t / duration)."""
        via_times = duration * cycloid_inverse(curve.knots)
        via_times[0], via_times[-1] = 0.0, duration
        return cls(joint_names, curve, [CurvePiece(Cycloid(duration), 0.0, duration)], via_times)

    @property
    def duration(self) -> float:
        """Return the time (s) from the start to rest at the end."""
        return float(self._t1[-1])

    @property
    def start(self) -> np.ndarray:
        """Return the configuration (n,) at t = 0."""
        return self.curve(self._u0)[0]

    @property
    def end(self) -> np.ndarray:
        """Return the configuration (n,) at the end."""
        return self.curve(self._u1)[0]

    def piece_at(self, t: float) -> int | None:
        """Return the index of the piece running at time t (s), None before 0 or after the end."""
        if t < 0.0 or t > self._t1[-1]:
            return None
        return int(min(np.searchsorted(self._t1, t, side='left'), len(self.pieces) - 1))

    def _u(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        u, ud, udd = np.full(t.size, self._u1), np.zeros(t.size), np.zeros(t.size)
        u[t <= 0.0] = self._u0
        idx = np.minimum(np.searchsorted(self._t1, t, side='left'), len(self.pieces) - 1)
        inside = (t > 0.0) & (t < self._t1[-1])
        for i in np.unique(idx[inside]):
            sel = inside & (idx == i)
            u[sel], ud[sel], udd[sel] = self.pieces[i].law_at(t[sel])
        return u, ud, udd

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Return q, qd, qdd (K, n) at times t (K,) s.

        q = curve(u), qd = q'(u) du/dt, qdd = q''(u) (du/dt)^2 + q'(u) d2u/dt2.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        u, ud, udd = self._u(t)
        d1 = self.curve(u, 1)
        q = self.curve(u)
        return q, d1 * ud[:, None], self.curve(u, 2) * (ud * ud)[:, None] + d1 * udd[:, None]

    def marks(self) -> np.ndarray:
        """Return 0, the end, every piece boundary and every via time (s)."""
        return np.concatenate([[0.0, self.duration], [p.t1 for p in self.pieces],
                               self.via_times])

    def sample(self, dt: float) -> SampledTrajectory:
        """Return samples every dt s from 0, plus every mark (sampling.sample_times)."""
        return sampled(self, dt)

    def _stop_duration(self, u0: float, ud0: float, v: np.ndarray, a: np.ndarray) -> float | None:
        """
        Return the shortest proven Stop duration Ts (s) from u0 at du/dt = ud0 > 0, or None.

        The stop covers [u0, u0 + ud0 Ts / 2] with 0 <= du/dt <= ud0 and
        |d2u/dt2| <= ud0 pi / (2 Ts), so |qd_j| <= V_j ud0 and |qdd_j| <= A_j ud0^2
        + V_j ud0 pi / (2 Ts) with V_j, A_j the exact maxima of |q'_j|, |q''_j| there.
        """
        Ts = 0.0
        for _ in range(60):
            u1 = u0 + 0.5 * ud0 * Ts
            if u1 > self._u1:
                return None
            V, A = self.curve.maxima_on(u0, u1)
            room = a - A * ud0 * ud0
            if np.any(V * ud0 > v) or np.any(room <= 0.0):
                return None
            need = float(np.max(math.pi * V * ud0 / (2.0 * room)))
            if 0.0 < Ts and need <= Ts:
                return Ts
            Ts = 1.001 * need
        return None

    def stop_at(self, t: float, model: RobotModel, search_steps: int = 200):
        """
        Return a motion from time t (re-based to 0) that comes to rest on the same curve.

        Within the limits; position and velocity at its start equal this motion's at t.
        A `Stop` on u from t when its proven bound (_stop_duration) holds; otherwise the
        current motion continues to the first of `search_steps` later instants of the
        running piece where it holds; without one, the rest of this motion (it ends at
        rest). At rest (before the start, at or after the end): a timing.Trajectory without
        pieces at the current position.
        """
        i = self.piece_at(t)
        q, qd, _ = self.evaluate(np.array([t]))
        if i is None or not np.any(qd[0]):
            return Trajectory(self.joint_names, q[0], [])
        p = self.pieces[i]
        if not isinstance(p.law, Stop):
            for t_switch in np.linspace(t, p.t1, search_steps + 1)[:-1]:
                u, ud, _ = p.law_at(np.array([t_switch]))
                u, ud = float(u[0]), float(ud[0])
                Ts = self._stop_duration(u, ud, model.velocity_limit, model.acceleration_limit)
                if Ts is not None:
                    head = []
                    if t_switch > t:
                        head = [CurvePiece(p.law, 0.0, t_switch - t, t - p.t0 + p.offset)]
                    stop = CurvePiece(Stop(u, ud, Ts), t_switch - t, Ts)
                    return SmoothTrajectory(self.joint_names, self.curve, head + [stop])
        rest = [CurvePiece(p.law, 0.0, p.t1 - t, t - p.t0 + p.offset)]
        rest += [CurvePiece(r.law, r.t0 - t, r.duration, r.offset) for r in self.pieces[i + 1:]]
        return SmoothTrajectory(self.joint_names, self.curve, rest)

    def is_clear_from(self, world: CollisionWorld, t: float,
                      deviation_fraction: float = 0.1) -> bool:
        """
        Whether the rest of the motion from time t (s) provably keeps world.margin.

        The chord sweeps of clearance.verify, restricted to the curve still ahead.
        """
        u_now = float(self._u(np.array([float(t)]))[0][0])
        if u_now >= self._u1 or not world.obstacles:
            return True
        return is_clear_between(world, self.curve, u_now, self._u1, deviation_fraction)


class Chain:
    """
    `first` then `second` (s), which starts where `first` ends (position and velocity).

    A pre-empting or stopping prefix followed by a new motion; each part is any Motion.
    """

    def __init__(self, first: Motion, second: Motion):
        self.first, self.second = first, second
        self.joint_names = first.joint_names

    @property
    def duration(self) -> float:
        """Return the time (s) of both parts."""
        return self.first.duration + self.second.duration

    @property
    def start(self) -> np.ndarray:
        """Return the configuration (n,) at t = 0."""
        return self.first.start

    @property
    def end(self) -> np.ndarray:
        """Return the configuration (n,) at the end."""
        return self.second.end

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return q, qd, qdd (K, n) at times t (K,) s."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        d = self.first.duration
        head = t <= d
        out = [np.empty((t.size, len(self.joint_names))) for _ in range(3)]
        for sel, part, shift in ((head, self.first, 0.0), (~head, self.second, d)):
            if np.any(sel):
                for o, v in zip(out, part.evaluate(t[sel] - shift)):
                    o[sel] = v
        return out[0], out[1], out[2]

    def marks(self) -> np.ndarray:
        """Return the times (s) both parts must hold, the second's shifted to this clock."""
        return np.concatenate([self.first.marks(), self.first.duration + self.second.marks()])

    def sample(self, dt: float) -> SampledTrajectory:
        """Return samples every dt s from 0, plus the junction and both parts' marks."""
        return sampled(self, dt)

    def stop_at(self, t: float, model: RobotModel):
        """Return the stop of the part running at t (its stop_at, t re-based to it)."""
        d = self.first.duration
        return self.first.stop_at(t, model) if t <= d else self.second.stop_at(t - d, model)

    def is_clear_from(self, world: CollisionWorld, t: float) -> bool:
        """Whether the rest of the chain from time t (s) provably keeps world.margin."""
        d = self.first.duration
        if t > d:
            return self.second.is_clear_from(world, t - d)
        return self.first.is_clear_from(world, t) and self.second.is_clear_from(world, 0.0)


def then(first: Motion, second: Motion) -> Motion:
    """
    Return `first` followed by `second`.

    Two timing.Trajectory merge into one (Trajectory.then: its pieces, sampled as before);
    any other pair is a Chain.
    """
    if isinstance(first, Trajectory) and isinstance(second, Trajectory):
        return first.then(second)
    return Chain(first, second)


def rest_is_clear(world: CollisionWorld, motion: Motion, t: float) -> bool:
    """
    Whether the rest of `motion` from time t (s) provably keeps world.margin (m).

    Straight pieces by their line sweeps, curves by their chord sweeps (Motion.is_clear_from).
    """
    return motion.is_clear_from(world, t)
