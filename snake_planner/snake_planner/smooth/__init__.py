"""
One smooth motion through a plan's via configurations, at rest only at its ends (no rclpy).

The planner (planning.plan) stops at every waypoint: one rest-to-rest cycloid per segment.
This package joins the same waypoints (m, n) with one curve and one time law, the paper's
"one cycloid over the whole path" (docs/planning.md, "Smooth profile"). Its modules, each
importing only those before it:

- errors: SmoothError and its REASONS;
- curve: the geometric path, a natural cubic C2 spline q(u), u in [0, 1] (Curve);
- duration: the shortest proven duration T of u = s(t / T) and the knot-spacing search;
- sampling: sample times that keep every via time and piece boundary;
- clearance: proof that the whole curve keeps the margin, by chord sweeps;
- motion: the Motion protocol planner_node streams from, SmoothTrajectory, Chain, then and
  rest_is_clear;
- fit: smooth_trajectory and smooth_plan (fit, time, verify, reshape) and SmoothReport;
- profiles: the profile choice (PROFILES, timed_plan).

Times in s, positions in m (insertion) or rad, configurations ordered as model.joint_names.
"""
from .clearance import chord_parameters, verify
from .curve import Curve
from .duration import best_spacing, GRID, shortest_duration
from .errors import REASONS, SmoothError
from .fit import distinct_waypoints, smooth_plan, smooth_trajectory, SmoothReport
from .motion import Chain, CurvePiece, Motion, rest_is_clear, SmoothTrajectory, then
from .profiles import PROFILES, Timed, timed_plan
from .sampling import sample_times

__all__ = [
    'best_spacing', 'Chain', 'chord_parameters', 'Curve', 'CurvePiece', 'distinct_waypoints',
    'GRID', 'Motion', 'PROFILES', 'REASONS', 'rest_is_clear', 'sample_times', 'shortest_duration',
    'smooth_plan', 'smooth_trajectory', 'SmoothError', 'SmoothReport', 'SmoothTrajectory',
    'then', 'Timed', 'timed_plan', 'verify',
]
