"""
robot_node's tracking of a teleop setpoint stream, without rclpy.

robot_node's tracking of a teleop setpoint stream, without rclpy: teleop's setpoints from q = 0 to
the paper circle's centre arrive late and in bursts (stalls of a loaded machine); the simulated
robot (SetpointPlayback + LimitedTracker, what robot_node steps per state) must keep the tip speed
cap on its own motion, by pinocchio FK (testkit/safety_oracle.py), and its limits by finite
differences. Chasing only the newest setpoint (robot_node before issue 12's review) breaks the cap
there.
"""
import numpy as np
import pytest
from snake_description import default_model
from snake_dynamics.playback import SetpointPlayback
from snake_dynamics.tracker import LimitedTracker
from snake_planner.teleop import TeleopConfig, TeleopCore
from testkit.safety_oracle import SafetyChecker

MODEL = default_model()
CAP = 0.02
PERIOD = 10_000_000


@pytest.fixture(scope='module')
def setpoints():
    core = TeleopCore(MODEL, TeleopConfig.for_model(MODEL))
    core.set_joint_state(np.zeros(6))
    core.command_target(np.array([0.19, 0.02, 0.13]), 0)
    steps = []
    for k in range(1, 1200):
        steps += core.step(k * PERIOD)
        if core.idle:
            break
    return steps


def arrivals(steps, seed):
    """
    Return arrival times (ns) of the setpoints: latency and stalls.

    Arrival times (ns): 1-6 ms latency, and every ~0.5 s a stall of 50-300 ms after which the
    stalled setpoints arrive together.
    """
    rng = np.random.default_rng(seed)
    t = np.array([s.t_ns for s in steps]) + rng.integers(1_000_000, 6_000_000, len(steps))
    k = 0
    while k < len(t):
        k += int(rng.integers(30, 70))
        stall = int(rng.integers(50_000_000, 300_000_000))
        release = t[min(k, len(t) - 1)] + stall
        t[k:] = np.where(t[k:] < release, release, t[k:])
    return np.maximum.accumulate(t)


def simulate(steps, arrive, playback: bool):
    tracker = LimitedTracker(MODEL.lower, MODEL.upper, MODEL.velocity_limit,
                             MODEL.acceleration_limit, PERIOD * 1e-9, np.zeros(6))
    pb = SetpointPlayback(MODEL.acceleration_limit, PERIOD * 1e-9)
    target, i, Q = np.zeros(6), 0, []
    for tick in range(int((arrive[-1] - arrive[0]) / PERIOD) + 300):
        now = arrive[0] + tick * PERIOD
        while i < len(steps) and arrive[i] <= now:
            pb.add(steps[i].t_ns, steps[i].q, steps[i].qd)
            target = steps[i].q
            i += 1
        Q.append(tracker.step(*(pb.step() if playback and pb.active else (target, None))).q)
    return np.array(Q)


@pytest.mark.parametrize('seed', range(4))
def test_a_late_and_bursty_stream_keeps_the_tip_speed_cap_on_the_robot(setpoints, seed):
    checker = SafetyChecker(MODEL)
    arrive = arrivals(setpoints, seed)
    Q = simulate(setpoints, arrive, playback=True)
    t = np.arange(len(Q)) * PERIOD * 1e-9
    assert checker.check(t, Q).ok
    tips = checker.frame_origins(Q)[:, -1]
    speed = np.linalg.norm(np.diff(tips, axis=0), axis=1) / (PERIOD * 1e-9)
    assert speed.max() <= CAP * 1.01, speed.max() / CAP
    goal = checker.frame_origins(setpoints[-1].q)[0, -1]
    assert np.linalg.norm(tips[-1] - goal) < 1e-9          # and it arrives
    chased = checker.frame_origins(simulate(setpoints, arrive, playback=False))[:, -1]
    chase_speed = np.linalg.norm(np.diff(chased, axis=0), axis=1) / (PERIOD * 1e-9)
    assert chase_speed.max() > CAP * 1.5                    # what the previous tracking did
