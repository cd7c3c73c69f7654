"""
A smooth motion through waypoints, fitted, timed, verified and reshaped (no rclpy).

smooth_trajectory fits the curve (curve.Curve, duration.best_spacing), refuses one that
leaves the position limits (checked at the analytic extrema of every cubic piece) and times
it (duration.shortest_duration). smooth_plan does that through a plan's waypoints, proves
the clearance (clearance.verify) and reshapes the curve where it fails. Times in s,
positions in m (insertion) or rad, distances in m; docs/planning.md describes the method.
"""
from __future__ import annotations

from dataclasses import dataclass
import time

import numpy as np
from snake_description.model import RobotModel

from .clearance import verify
from .duration import best_spacing, shortest_duration
from .errors import SmoothError
from .motion import SmoothTrajectory
from ..collision import CollisionWorld, link_label
from ..planning import Plan
from ..report import StatusValues


@dataclass(frozen=True)
class SmoothReport(StatusValues):
    """
    How a smooth motion was built; values() gives it with keys smooth_<field>.

    build_time_s: time to fit, time and verify the motion; duration_s (s);
    min_clearance_m: the smallest exact clearance at the checked curve samples and where
    (min_clearance_link, min_clearance_obstacle, min_clearance_u); the whole curve is proven
    to keep >= margin_m; deviation_m: the chord deviation bound the sweeps added to the
    margin (m); chords: straight segments swept; sweep_samples: configurations the sweeps
    checked; reshapes: refits needed (smooth_plan); inserted: knots added on the plan's
    segments; peak_velocity_fraction, peak_acceleration_fraction (n,): peak |qd| / v_max and
    |qdd| / a_max per joint on 20001 uniform samples (<= speed_scale).
    """

    prefix = 'smooth_'

    build_time_s: float
    duration_s: float
    min_clearance_m: float
    min_clearance_link: str
    min_clearance_obstacle: str
    min_clearance_u: float
    margin_m: float
    deviation_m: float
    chords: int
    sweep_samples: int
    reshapes: int
    inserted: int
    peak_velocity_fraction: np.ndarray
    peak_acceleration_fraction: np.ndarray


def distinct_waypoints(waypoints: np.ndarray,
                       tol: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """
    Return (W, index): the waypoints (m, n) without consecutive repeats, and their rows.

    Repeats: |dq|_inf <= tol (m or rad). index: for every input waypoint the index of its
    row in W.
    """
    W = np.asarray(waypoints, dtype=float)
    keep = np.concatenate([[True], np.max(np.abs(np.diff(W, axis=0)), axis=1) > tol])
    return W[keep], np.cumsum(keep) - 1


def smooth_trajectory(model: RobotModel, waypoints: np.ndarray, speed_scale: float = 1.0,
                      timing_tolerance: float = 1e-3) -> SmoothTrajectory:
    """
    Return the shortest cycloid-timed spline motion through the configurations `waypoints`.

    waypoints (m, n); within speed_scale * every joint's velocity and acceleration limit
    and inside the position limits. Raises SmoothError ('too_few_waypoints',
    'position_limits').
    """
    if not 0.0 < speed_scale <= 1.0:
        raise ValueError(f'speed_scale must be in (0, 1], got {speed_scale}')
    W = np.asarray(waypoints, dtype=float)
    if W.ndim == 2 and W.shape[1] == model.n_joints and W.shape[0] >= 1:
        W, _ = distinct_waypoints(W)
    if W.ndim != 2 or W.shape[1] != model.n_joints or W.shape[0] < 2:
        raise SmoothError('too_few_waypoints',
                          f'a smooth motion needs at least two distinct {model.n_joints}-joint '
                          f'waypoints, got shape {np.shape(waypoints)}')
    v, a = speed_scale * model.velocity_limit, speed_scale * model.acceleration_limit
    curve = best_spacing(W, v, a)
    lo, hi, ulo, uhi = curve.extent()
    below, above = lo < model.lower, hi > model.upper
    if np.any(below | above):
        j = int(np.argmax(below | above))
        value, u = (lo[j], ulo[j]) if below[j] else (hi[j], uhi[j])
        raise SmoothError('position_limits',
                          f'the spline leaves the limits of {model.joint_names[j]}: '
                          f'{value:.6g} at u = {u:.4f} outside [{model.lower[j]:.6g}, '
                          f'{model.upper[j]:.6g}]', j, u, curve.interval(u))
    return SmoothTrajectory.whole(model.joint_names, curve,
                                  shortest_duration(curve, v, a, timing_tolerance))


def smooth_plan(world: CollisionWorld, result: Plan, speed_scale: float = 1.0,
                deviation_fraction: float = 0.1,
                max_reshapes: int = 12) -> tuple[SmoothTrajectory, np.ndarray, SmoothReport]:
    """
    Return the smooth, verified motion through a plan's waypoints, its via times and report.

    The waypoints start with the plan's start; the via times (s) are when the motion passes
    the requested via-points (like Plan.via_times).

    Reshaping: when the spline leaves the position limits or the margin in the interval
    between two waypoints, points at 1/3 and 2/3 of the straight joint-space segment
    between them (the line the planner swept clear, inside the limits box) are added as
    knots and the curve refitted, at most `max_reshapes` times. Raises the last SmoothError
    when that does not succeed: the caller then keeps result.trajectory.
    """
    t0 = time.perf_counter()
    model = world.model
    W, index = distinct_waypoints(result.waypoints)
    origin = np.arange(W.shape[0])          # row of W -> distinct waypoint, -1 when inserted
    for attempt in range(max_reshapes + 1):
        try:
            trajectory = smooth_trajectory(model, W, speed_scale)
            clearance, link, obstacle, u, deviation, chords, samples = verify(
                world, trajectory.curve, deviation_fraction)
            break
        except SmoothError as e:
            if e.reason == 'too_few_waypoints' or attempt == max_reshapes:
                raise
            i = e.interval
            extra = W[i] + np.array([[1.0 / 3.0], [2.0 / 3.0]]) * (W[i + 1] - W[i])
            W = np.vstack([W[:i + 1], extra, W[i + 1:]])
            origin = np.concatenate([origin[:i + 1], [-1, -1], origin[i + 1:]])
    row = np.full(int(origin.max()) + 1, -1)
    row[origin[origin >= 0]] = np.nonzero(origin >= 0)[0]
    via_times = trajectory.via_times[row[index[np.asarray(result.via_index, dtype=int)]]]
    _, qd, qdd = trajectory.evaluate(np.linspace(0.0, trajectory.duration, 20001))
    report = SmoothReport(
        build_time_s=time.perf_counter() - t0, duration_s=trajectory.duration,
        min_clearance_m=clearance, min_clearance_link=link_label(link) if link >= 0 else '',
        min_clearance_obstacle=world.obstacles[obstacle].label if obstacle >= 0 else '',
        min_clearance_u=u, margin_m=world.margin, deviation_m=deviation, chords=chords,
        sweep_samples=samples, reshapes=attempt, inserted=int(np.sum(origin < 0)),
        peak_velocity_fraction=np.max(np.abs(qd), axis=0) / model.velocity_limit,
        peak_acceleration_fraction=np.max(np.abs(qdd), axis=0) / model.acceleration_limit)
    return trajectory, via_times, report
