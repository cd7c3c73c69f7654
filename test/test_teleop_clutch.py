"""
Master mode over 100 clutch cycles: no jump at engage, exact scaling.

Master mode over 100 clutch cycles: while released the master wanders (and the tip holds); at every
engage the offset is taken anew, so no setpoint step moves the tip faster than the cap (no jump),
and while engaged the tip's displacement is motion_scale times the master's (exact to 1 % once the
tremor filter has settled). Tip positions by pinocchio FK (testkit/safety_oracle.py), limits by its
finite differences.
"""
import numpy as np
from snake_description import default_model
from snake_kinematics import solve
from snake_planner.teleop import TeleopConfig, TeleopCore
from testkit.safety_oracle import SafetyChecker

MODEL = default_model()
PERIOD = 10_000_000
START = solve(MODEL, np.array([0.22, 0.03, 0.15]), seed=np.zeros(6)).q


def test_100_clutch_cycles_no_jump_at_engage_and_exact_scaling():
    checker = SafetyChecker(MODEL)
    scale = 0.2
    config = TeleopConfig.for_model(MODEL, motion_scale=scale, tremor_cutoff_hz=4.0)
    core = TeleopCore(MODEL, config)
    core.set_joint_state(START)
    rng = np.random.default_rng(12)
    master = np.array([0.1, -0.3, 0.2])
    steps, t, ratios = [], 0, []

    def hold(m, cycles):
        nonlocal t
        for _ in range(cycles):
            for j in range(5):                 # 500 Hz master samples
                core.command_master(m, t + j * 2_000_000)
            t += PERIOD
            steps.extend(core.step(t))

    def tip():
        return checker.frame_origins(core.q)[0, -1]
    for cycle in range(100):
        core.set_clutch(False, t)
        wander = master + rng.normal(scale=0.05, size=3)      # the hand repositions, released
        hold(wander, 5)
        master = wander
        core.set_clutch(True, t)
        engaged_at = len(steps)
        before = tip()
        hold(master, 3)                        # engaged, master still: nothing moves
        assert np.linalg.norm(tip() - before) < 1e-12, cycle
        move = rng.normal(size=3)
        move *= rng.uniform(0.01, 0.03) / np.linalg.norm(move)     # 2-6 mm of tip
        start = tip()
        hold(master + move, 100)               # 1 s: the filter settles, the tip arrives
        master = master + move
        got = tip() - start
        ratios.append(np.linalg.norm(got) / (scale * np.linalg.norm(move)))
        error = np.linalg.norm(got - scale * move)
        assert error <= 0.01 * scale * np.linalg.norm(move), (cycle, got, move)
        if engaged_at >= 1 and len(steps) > engaged_at + 1:
            Q = np.array([s.q for s in steps[engaged_at - 1:engaged_at + 5]])
            tips = checker.frame_origins(Q)[:, -1]
            jump = np.max(np.linalg.norm(np.diff(tips, axis=0), axis=1))
            assert jump <= 0.02 * 0.01 * 1.01                       # no jump
    Q = np.array([s.q for s in steps])
    times = np.array([s.t_ns for s in steps]) * 1e-9
    report = checker.check(times, Q)
    assert report.ok, report.violations[:5]
    tips = checker.frame_origins(Q)[:, -1]
    speed = np.linalg.norm(np.diff(tips, axis=0), axis=1) / np.diff(times)
    assert speed.max() <= 0.02 * 1.01
    print(f'100 clutch cycles: scaling ratio {min(ratios):.5f}..{max(ratios):.5f}, '
          f'worst tip speed / cap {speed.max() / 0.02:.4f}')
