"""
Setpoint tracking that never leaves the position, velocity and acceleration limits.

Discrete time with a fixed step dt and the update v' = v + a dt, q' = q + v' dt (per joint,
vectorised over joints). The braking law is exact for that update: `stopping_speed(D)` is the
largest speed from which braking at the full acceleration limit, step by step, stops within
the distance D. Bounding the speed toward each position limit by it (and the speed toward the
setpoint, which gives time-optimal, overshoot-free moves) keeps every published state inside
all three limits, by induction from a state at rest inside the limits.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np


def stopping_speed(distance, accel, dt) -> np.ndarray:
    """
    Return the largest speed from which braking stops within `distance`.

    Largest speed v >= 0 (m/s or rad/s) with which the next step plus braking by accel*dt per step
    travels at most `distance` (>= 0): the steps move v dt, (v - a dt) dt, ...

    With v = (m + f) a dt (m integer, 0 <= f < 1) that distance is a dt^2 (m + 1)(m/2 + f);
    solving it for v gives the closed form below.
    """
    distance = np.maximum(np.asarray(distance, dtype=float), 0.0)
    unit = accel * dt * dt
    x = distance / unit
    m = np.floor((np.sqrt(1.0 + 8.0 * x) - 1.0) / 2.0)
    f = np.clip(x / (m + 1.0) - m / 2.0, 0.0, 1.0)
    return (m + f) * accel * dt


class TrackerState(NamedTuple):
    """Position (m or rad), velocity and acceleration of every joint after a step."""

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray


class LimitedTracker:
    """
    Follows a setpoint (target position, optional target velocity) within the limits.

    lower, upper: position limits; velocity_limit, acceleration_limit: positive (n,) arrays;
    dt: step (s); q0: initial position, clamped into the limits; the robot starts at rest.
    """

    def __init__(self, lower, upper, velocity_limit, acceleration_limit, dt: float, q0):
        self.lower, self.upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
        self.vmax = np.asarray(velocity_limit, dtype=float)
        self.amax = np.asarray(acceleration_limit, dtype=float)
        if not (dt > 0 and np.all(self.vmax > 0) and np.all(self.amax > 0)
                and np.all(self.lower <= self.upper)):
            raise ValueError('tracker needs dt > 0, positive velocity/acceleration limits and '
                             'lower <= upper')
        self.dt = float(dt)
        q0 = np.asarray(q0, dtype=float)
        if q0.shape != self.lower.shape or not np.all(np.isfinite(q0)):
            raise ValueError(f'initial position must be {self.lower.shape[0]} finite numbers')
        self.q = np.clip(q0, self.lower, self.upper)
        self.v = np.zeros_like(self.q)

    def step(self, target, target_velocity=None) -> TrackerState:
        """
        Advance one dt toward `target`.

        Advance one dt toward `target` (clamped into the limits by the caller or here), feeding
        `target_velocity` forward when given. Returns the new state.
        """
        target = np.clip(np.asarray(target, dtype=float), self.lower, self.upper)
        v_ref = np.zeros_like(self.q) if target_velocity is None else np.asarray(target_velocity,
                                                                                 dtype=float)
        dv = self.amax * self.dt
        error = target - self.q
        wanted = v_ref + np.sign(error) * stopping_speed(np.abs(error), self.amax, self.dt)
        high = np.minimum.reduce([self.vmax, self.v + dv,
                                  stopping_speed(self.upper - self.q, self.amax, self.dt)])
        low = np.maximum.reduce([-self.vmax, self.v - dv,
                                 -stopping_speed(self.q - self.lower, self.amax, self.dt)])
        v = np.minimum(np.maximum(wanted, low), high)
        a = (v - self.v) / self.dt
        self.q = np.clip(self.q + v * self.dt, self.lower, self.upper)  # guards rounding only
        self.v = v
        return TrackerState(self.q.copy(), v.copy(), a)
