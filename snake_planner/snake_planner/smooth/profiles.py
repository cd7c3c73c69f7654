"""
The profile choice: a plan's motion timed per via-point or smooth (no rclpy).

planner_node's parameter `profile`: timed_plan(world, plan, profile) gives a plan's motion as
'stop_at_via_points' (as planned: a cycloid per segment, at rest at every via-point) or
'smooth' (fit.smooth_plan: at rest only at its ends), falling back to the first, with the
reason, when smoothing refuses. Times in s.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import SmoothError
from .fit import smooth_plan
from ..collision import CollisionWorld
from ..planning import Plan

PROFILES = ('stop_at_via_points', 'smooth')   # planner_node's time laws: the paper's, and ours


@dataclass(frozen=True)
class Timed:
    """
    A plan's motion as a profile times it.

    trajectory: timing.Trajectory (rest at every via-point) or SmoothTrajectory (rest at
    the ends only), from the plan's start to its end; via_times (s): when it passes each
    requested via-point (like Plan.via_times); profile: the one that ran (PROFILES);
    values: the plan report's status values, with duration_s, min_clearance_*,
    peak_*_fraction those of this trajectory; refused: the SmoothError when 'smooth' was
    asked for and fell back to 'stop_at_via_points'.
    """

    trajectory: object
    via_times: np.ndarray
    profile: str
    values: dict
    refused: SmoothError | None = None


def timed_plan(world: CollisionWorld, result: Plan, profile: str,
               speed_scale: float = 1.0) -> Timed:
    """
    Return the plan's motion under `profile`.

    'stop_at_via_points' is result.trajectory as planned; 'smooth' is smooth_plan (proven
    limits and clearance against `world`) with the values of its report (smooth_*), the
    per-via-point duration as stop_at_via_points_duration_s and, instead of the planned
    piece, the curve parameter of the closest approach (smooth_min_clearance_u). When
    smooth_plan refuses, the planned motion with smooth_refused (its reason) and
    smooth_refused_message in the values.
    """
    if profile not in PROFILES:
        raise ValueError(f'profile must be one of {PROFILES}, got {profile!r}')
    values = result.report.values()
    if profile == 'stop_at_via_points':
        return Timed(result.trajectory, result.via_times, profile, values)
    try:
        trajectory, via_times, report = smooth_plan(world, result, speed_scale)
    except SmoothError as e:
        return Timed(result.trajectory, result.via_times, 'stop_at_via_points',
                     {**values, 'smooth_refused': e.reason, 'smooth_refused_message': str(e)}, e)
    del values['min_clearance_segment']
    values.update(report.values())
    values.update({'stop_at_via_points_duration_s': result.report.duration_s,
                   'duration_s': report.duration_s,
                   'min_clearance_m': report.min_clearance_m,
                   'min_clearance_link': report.min_clearance_link,
                   'min_clearance_obstacle': report.min_clearance_obstacle,
                   'peak_velocity_fraction': values['smooth_peak_velocity_fraction'],
                   'peak_acceleration_fraction': values['smooth_peak_acceleration_fraction']})
    return Timed(trajectory, via_times, 'smooth', values)
