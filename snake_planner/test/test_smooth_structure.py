"""
The smooth package's shape: a one-way import chain, one Motion protocol, one report base.

Read from the source (ast) and from the classes, not from the package's own claims.
"""
import ast
from dataclasses import fields
from pathlib import Path

import numpy as np
from snake_description import default_model
from snake_planner import smooth
from snake_planner.planning import PlanReport
from snake_planner.smooth import Chain, Motion, SmoothReport, SmoothTrajectory
from snake_planner.timing import cycloid_trajectory, Trajectory

ORDER = ('errors', 'curve', 'duration', 'sampling', 'clearance', 'motion', 'fit', 'profiles')
PACKAGE = Path(smooth.__file__).parent


def test_each_module_imports_only_modules_before_it():
    assert sorted(p.stem for p in PACKAGE.glob('*.py') if p.stem != '__init__') == sorted(ORDER)
    for i, name in enumerate(ORDER):
        tree = ast.parse((PACKAGE / f'{name}.py').read_text())
        inside = {n.module for n in ast.walk(tree)
                  if isinstance(n, ast.ImportFrom) and n.level == 1 and n.module}
        assert inside <= set(ORDER[:i]), (name, inside - set(ORDER[:i]))


def test_the_three_motions_have_every_member_of_the_motion_protocol():
    members = [m for m in vars(Motion) if not m.startswith('_')] + ['joint_names']
    model = default_model()
    straight = cycloid_trajectory(model, np.array([np.zeros(6), np.full(6, 1e-3)]))
    smooth_motion = smooth.smooth_trajectory(
        model, np.array([np.zeros(6), np.full(6, 1e-3), np.full(6, 2e-3) * [1, 1, -1, 1, 1, 1]]))
    for motion in (straight, smooth_motion, Chain(straight, smooth_motion)):
        assert isinstance(motion, (Trajectory, SmoothTrajectory, Chain))
        missing = [m for m in members if not hasattr(motion, m)]
        assert not missing, (type(motion).__name__, missing)
        assert motion.marks()[0] == 0.0 and max(motion.marks()) == motion.duration


def test_report_values_are_every_field_in_order_with_arrays_as_float_lists():
    plan_keys = ['planning_time_s', 'n_via', 'n_intermediate', 'candidates', 'sweeps',
                 'min_clearance_m', 'min_clearance_link', 'min_clearance_obstacle',
                 'min_clearance_segment', 'duration_s', 'peak_velocity_fraction',
                 'peak_acceleration_fraction']   # the status keys of the recorded replays
    assert [f.name for f in fields(PlanReport)] == plan_keys
    report = SmoothReport(*range(12), np.array([0.5, 1]), np.array([2, 0.25]))
    values = report.values()
    assert list(values) == ['smooth_' + f.name for f in fields(SmoothReport)]
    assert values['smooth_chords'] == 8 and values['smooth_peak_velocity_fraction'] == [0.5, 1.0]
    assert all(type(v) is float for v in values['smooth_peak_acceleration_fraction'])
