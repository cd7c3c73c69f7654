"""
Property test of the teleoperation core over random start poses.

125 random start poses in ./snake test, 1000 with --full-counts (./snake bench full_counts):
q = 0 exactly, near-stretched, next to joint limits, next to obstacles, anywhere; and random
command sequences (Twist, absolute targets, master + clutch), run in process on the core's grid.

Every setpoint is checked by the independent oracle (testkit/safety_oracle.py: pinocchio FK,
coal distances, finite differences): joint position, velocity and acceleration limits,
clearance margin, the tip speed cap (FK of consecutive setpoints, <= 1 % over) and the tip's
distance from the commanded straight line (<= 0.5 mm; see teleop_scenarios.py for how the
line is found without asking the core). Then reachable targets (FK of in-limit poses) are
reached from such starts, joint-space detours included (a scenario may end before its motion:
those are reached here).
"""
import os
import time

import numpy as np
import pytest
from snake_description import default_model
from snake_planner.teleop import TeleopConfig, TeleopCore, tip_positions
from testkit.safety_oracle import SafetyChecker
from testkit.teleop_scenarios import CAP_TOL, LINE_TOL, run_scenario, start_pose

MODEL = default_model()
KINDS = ('zero', 'stretched', 'limits', 'obstacles', 'random')
FULL_COUNTS = os.environ.get('SNAKE_FULL_COUNTS') == '1'   # ./snake bench full_counts
SCENARIOS = 1000 if FULL_COUNTS else 125   # 25 of each kind in the suite


@pytest.fixture(scope='module')
def checker():
    return SafetyChecker(MODEL)


def test_every_setpoint_keeps_cap_line_limits_and_clearance_from_random_starts(checker):
    start = time.process_time()
    worst_speed = worst_dev = 0.0
    setpoints = exempt = not_at_rest = 0
    failures = []
    for i in range(SCENARIOS):
        kind = KINDS[i % len(KINDS)]
        out = run_scenario(np.random.default_rng([20261216, i]), MODEL, checker, kind)
        setpoints += out.setpoints
        exempt += out.exempt
        not_at_rest += not out.at_rest
        worst_speed = max(worst_speed, out.worst_speed_ratio)
        worst_dev = max(worst_dev, out.worst_line_dev)
        if out.violations:
            failures.append((i, kind, out.violations[:3]))
    print(f'{SCENARIOS} scenarios, {setpoints} setpoints ({exempt} in joint space), worst tip '
          f'speed / cap {worst_speed:.4f}, worst line deviation {worst_dev * 1e3:.3f} mm, '
          f'{not_at_rest} still moving at the end, {time.process_time() - start:.1f} s CPU')
    assert not failures, failures[:5]
    assert worst_speed <= CAP_TOL and worst_dev <= LINE_TOL
    assert setpoints > 20 * SCENARIOS
    assert exempt < setpoints // 3           # the straight line is the rule


def test_reachable_targets_are_reached_from_any_start(checker):
    kinds = ('zero', 'stretched', 'limits', 'random')
    for i in range(24):
        rng = np.random.default_rng([99, i])
        q0 = start_pose(rng, MODEL, kinds[i % 4])
        q_goal = np.clip(q0 + rng.normal(scale=0.3, size=6), MODEL.lower, MODEL.upper)
        goal = checker.frame_origins(q_goal)[0, -1]           # reachable by construction
        core = TeleopCore(MODEL, TeleopConfig.for_model(MODEL))
        core.set_joint_state(q0)
        core.command_target(goal, 0)
        d0 = float(np.linalg.norm(goal - checker.frame_origins(q0)[0, -1]))
        qs = [q0]
        for k in range(1, int((d0 / 0.02 + 30.0) * 100)):
            qs += [s.q for s in core.step(k * core.period_ns)]
            if core.idle:
                break
        err = float(np.linalg.norm(checker.frame_origins(qs[-1])[0, -1] - goal))
        assert core.idle and err < 1e-3, (i, kinds[i % 4], d0, err, core.reason)
        tips = checker.frame_origins(np.array(qs))[:, -1]
        assert np.max(np.linalg.norm(np.diff(tips, axis=0), axis=1)) <= 0.02 * 0.01 * CAP_TOL
        end = checker.frame_origins(qs[-1])[0, -1]
        assert np.allclose(tip_positions(MODEL, np.array(qs[-1:]))[0], end)   # FKs agree
