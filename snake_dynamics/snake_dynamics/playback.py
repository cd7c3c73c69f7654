"""
Playback of a stamped setpoint stream for robot_node's tracker (no rclpy).

A commander that streams setpoints (teleop_node, planner_node: position + velocity on a
grid of stamps, each position the motion's value at its stamp) has already shaped the motion
within the limits and the tip speed cap. Chasing only the newest setpoint breaks that: a
late or bunched setpoint makes every joint catch up on its own at its full speed, and the
tip leaves the path faster than commanded. So a stream is played back by its stamps instead:
the reference is the setpoints' linear interpolation at a playback time tau (stamp time, ns)
that starts `delay` behind the stream's first setpoint and advances at a rate r in [0, 1]
per period. r never exceeds 1, so the reference never moves faster than the stream; when the
stream runs dry (a late setpoint) r is lowered early enough to stop at the newest setpoint
(as fast as the acceleration limits allow), and raised again (by at most `warp_step` per
period) once setpoints are buffered. A stall therefore adds to the robot's lag behind the
stream; the lag is shed when the stream pauses at rest (the next motion is a new stream).
Each change of
r is chosen so that the reference's velocity changes by at most a_max dt per joint (the
stream's own acceleration plus the change of rate): the tracker can follow the reference
exactly, so it never has to catch up (which would move the joints each at its own speed).

A setpoint belongs to the stream when it comes with velocities, its stamp is 0.5 ms to
`max_gap` after the previous one and its position change agrees with its velocity (within
a_max dt^2 per joint: a backward difference or an instantaneous velocity of a motion within
the acceleration limit). The first setpoint of a stream, and any setpoint that is not part
of one, is left to the node's single-setpoint tracking.

Positions in m / rad (model joint order), velocities per s, times in ns.
"""
from __future__ import annotations

from collections import deque

import numpy as np

MIN_SPACING_NS = 500_000


class SetpointPlayback:
    """
    Stamp-timed playback of one setpoint stream (see the module docstring).

    acceleration_limit: (n,) per joint; period: the caller's step (s); delay: stamp time
    (s) kept buffered ahead of the playback; max_gap: the longest stamp gap (s) inside one
    stream; warp_step: the largest change of the playback rate per period; max_rate: the
    fastest playback relative to the stream.

    """

    def __init__(self, acceleration_limit, period: float, delay: float = 0.1,
                 max_gap: float = 1.0, warp_step: float = 0.05, max_rate: float = 1.0):
        self.acceleration_limit = np.asarray(acceleration_limit, float)
        self.period, self.delay, self.max_gap = float(period), float(delay), float(max_gap)
        self.warp_step, self.max_rate = float(warp_step), float(max_rate)
        self._buf: deque = deque()          # (stamp_ns, q) in stamp order
        self._tau = 0.0                     # playback time (stamp domain, ns, float)
        self.rate = 0.0
        self.active = False
        self._v: np.ndarray | None = None    # the last reference velocity
        self._newest_at_rest = True          # the newest setpoint has zero velocity

    def reset(self) -> None:
        """Forget the stream (a setpoint that is no part of one arrived)."""
        self._buf.clear()
        self.active, self.rate, self._v = False, 0.0, None

    def add(self, stamp_ns: int, q: np.ndarray, qd: np.ndarray | None) -> bool:
        """Feed one setpoint; True if it continues a stream (the playback is then active)."""
        q = np.asarray(q, float).copy()
        if qd is None or stamp_ns <= 0:
            self.reset()
            return False
        if self._buf:
            last_stamp, last_q = self._buf[-1]
            gap = stamp_ns - last_stamp
            dt = gap * 1e-9
            consistent = np.all(np.abs(q - last_q - np.asarray(qd) * dt)
                                <= self.acceleration_limit * dt * dt + 1e-9)
            if MIN_SPACING_NS <= gap <= self.max_gap * 1e9 and consistent:
                if not self.active:
                    # from rest (a stream's usual start) at full rate, `delay` behind
                    at_rest = bool(np.all(q == last_q)) and not np.any(qd)
                    self.active = True
                    self.rate = self.max_rate if at_rest else 0.0
                    self._tau = float(last_stamp) - (self.delay * 1e9 if at_rest else 0.0)
                    self._v = np.zeros_like(q)
                self._buf.append((int(stamp_ns), q))
                self._newest_at_rest = not np.any(qd)
                return True
        self.reset()
        self._buf.append((int(stamp_ns), q))   # may start a stream
        return False

    def _at(self, tau: float, drop: bool = True) -> np.ndarray:
        """Return the stream's position at stamp time tau (drop: forget what lies behind)."""
        buf = self._buf
        if drop:
            while len(buf) >= 2 and buf[1][0] <= tau:
                buf.popleft()
        k = 0
        while k + 1 < len(buf) and buf[k + 1][0] <= tau:
            k += 1
        if k + 1 >= len(buf) or tau <= buf[k][0]:
            return buf[k][1].copy()
        (t0, q0), (t1, q1) = buf[k], buf[k + 1]
        lam = (tau - t0) / (t1 - t0)
        return q0 + lam * (q1 - q0)

    def _braking(self, rate: float, step: float) -> float:
        """Stamp time (s) the playback covers while its rate is lowered from `rate` to 0."""
        k = rate / step
        return self.period * rate * (k + 1.0) / 2.0

    def _stream_velocity(self) -> np.ndarray:
        """Return the stream's velocity (per s of stamp time) at the playback time."""
        buf = self._buf
        if len(buf) < 2:
            return np.zeros_like(buf[0][1])
        (t0, q0), (t1, q1) = buf[0], buf[1]
        return (q1 - q0) / ((t1 - t0) * 1e-9)

    def step(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the next period's reference: (position at its start, velocity over it)."""
        newest = self._buf[-1][0]
        ahead = (newest - self._tau) * 1e-9
        self._at(self._tau)                    # drop what is behind
        v = np.abs(self._stream_velocity())
        fast = v > 0.0
        step, brake = self.warp_step, 1.0
        if fast.any():
            room = float(np.min(self.acceleration_limit[fast] * self.period / v[fast]))
            step, brake = min(step, 0.2 * room), min(brake, room)
        step, brake = max(step, 1e-3), max(brake, self.warp_step)
        wanted = self.rate
        up = min(self.max_rate, self.rate + step)
        if self._newest_at_rest and ahead > 0.0:
            wanted = up                        # the stream itself stops at its newest setpoint
        elif ahead - up * self.period >= self._braking(up, brake) + 0.5 * self.delay:
            wanted = up
        elif ahead - self.rate * self.period < self._braking(self.rate, brake):
            wanted = max(0.0, self.rate - brake)
        q0 = self._at(self._tau)
        if all(np.array_equal(q, q0) for _, q in self._buf):
            self._tau, self._v = float(newest), np.zeros_like(q0)   # nothing moves ahead
            return q0, self._v.copy()
        dv = self.acceleration_limit * self.period

        def velocity(rate):
            tau = min(self._tau + rate * self.period * 1e9, float(newest))
            return tau, (self._at(tau, drop=False) - q0) / self.period

        def excess(v):
            return float(np.max(np.abs(v - self._v) - dv))
        # the rate closest to the wanted one whose velocity change the joints can follow
        best = None
        for rate in np.unique(np.clip([wanted, 0.5 * (wanted + self.rate), self.rate,
                                       self.rate - step, self.rate + step, 0.0],
                                      0.0, self.max_rate)):
            tau, v = velocity(rate)
            key = (max(excess(v), 0.0), abs(rate - wanted))
            if best is None or key < best[0]:
                best = (key, rate, tau, v)
        _, self.rate, self._tau, v = best
        self._v = v
        return q0, v
