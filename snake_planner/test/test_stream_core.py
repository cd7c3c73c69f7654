"""
SetpointStream (no ROS).

Idle means no work, a halt stops within the limits from the setpoint it is applied at, and an
installed plan continues the stop without a jump. The checks are finite differences of the
published setpoints at their stamps.
"""

import threading
import time

import numpy as np
from snake_description import default_model
from snake_planner.stream import Halt, SetpointStream
from snake_planner.timing import cycloid_trajectory

MODEL = default_model()
PERIOD_NS = 5_000_000


class Recorder:

    def __init__(self):
        self.t, self.q, self.qd, self.ended, self.checks = [], [], [], [], 0
        self.lock = threading.Lock()

    def publish(self, now, q, qd):
        with self.lock:
            self.t.append(now)
            self.q.append(q.copy())
            self.qd.append(qd.copy())

    def check(self, now):
        self.checks += 1
        return None

    def on_end(self, halt, meta, q):
        self.ended.append((halt, meta, q))


def make(rec):
    return SetpointStream(MODEL, PERIOD_NS, time.monotonic_ns, rec.publish, rec.check, rec.on_end)


def motion(a, b):
    return cycloid_trajectory(MODEL, np.array([a, b]))


def assert_within_limits(rec):
    t = np.array(rec.t, dtype=np.int64) * 1e-9
    q, qd = np.array(rec.q), np.array(rec.qd)
    dt = np.diff(t)[:, None]
    assert np.all(np.abs(np.diff(q, axis=0)) <= MODEL.velocity_limit * dt * (1 + 1e-6) + 1e-12)
    assert np.all(
        np.abs(np.diff(qd, axis=0)) <= MODEL.acceleration_limit * dt * (1 + 1e-6) + 1e-12
    )
    assert np.all(np.abs(qd) <= MODEL.velocity_limit * (1 + 1e-9))


def test_an_idle_stream_does_no_work():
    rec = Recorder()
    s = make(rec)
    try:
        time.sleep(0.2)
        assert rec.t == [] and rec.checks == 0 and s.ticks == 0
    finally:
        s.close()


def test_halt_then_install_is_continuous_and_the_end_is_reported():
    rec = Recorder()
    s = make(rec)
    a, b, c = (
        np.zeros(6),
        np.array([0.0, 0.3, -0.3, 0.4, 0.2, -0.4]),
        np.array([0.0, -0.2, 0.3, -0.2, 0.1, 0.3]),
    )
    try:
        gen = s.generation
        assert s.start_from_rest(gen, motion(a, b), {'stamp': 1})
        time.sleep(0.3)  # in full motion
        seq = s.halt()
        assert s.wait_applied(seq)
        gen, stop, _, meta, stopping = s.snapshot()
        assert stopping is not None and meta == {'stamp': 1}
        s.set_busy(True)
        time.sleep(0.02)  # "planning"
        offset = s.install(gen, motion(stop.end, c), {'stamp': 2})
        assert offset is not None
        s.set_busy(False)
        deadline = time.monotonic() + 10.0
        while not rec.ended and time.monotonic() < deadline:
            time.sleep(0.01)
        assert rec.ended and rec.ended[0][0] is None and rec.ended[0][1] == {'stamp': 2}
        np.testing.assert_allclose(rec.ended[0][2], c, atol=1e-12)
        assert np.abs(np.array(rec.qd)).max() > 0.1
        assert_within_limits(rec)
        assert s.install(gen, motion(c, a), {}) is None  # that generation is gone
    finally:
        s.close()


def test_a_final_halt_stops_to_rest_even_while_a_plan_is_pending():
    rec = Recorder()
    s = make(rec)
    try:
        assert s.start_from_rest(
            s.generation, motion(np.zeros(6), np.full(6, 0.3) * [0, 1, 1, 1, 1, 1]), {'stamp': 7}
        )
        time.sleep(0.25)
        s.set_busy(True)
        s.halt(Halt('stale_joint_states', {'joint_state_age_s': 0.6}, final=True))
        s.halt()  # a later pre-emption does not replace it
        deadline = time.monotonic() + 10.0
        while not rec.ended and time.monotonic() < deadline:
            time.sleep(0.01)
        halt, meta, q_end = rec.ended[0]
        assert halt.reason == 'stale_joint_states' and halt.final and meta == {'stamp': 7}
        assert halt.duration_s > 0 and halt.distance > 0 and np.all(np.array(rec.qd[-1]) == 0)
        n = len(rec.t)
        time.sleep(0.1)
        assert len(rec.t) == n, 'setpoints after a final stop'
        assert_within_limits(rec)
    finally:
        s.close()


def test_on_halt_names_the_motion_a_halt_stopped_even_when_installed_just_before():
    """
    A halt asked for while a plan is being installed stops the installed motion.

    on_halt gets the halt and the meta of the motion the tick actually stopped (the one
    installed after the halt was asked for), once per halt applied.
    """
    rec, halts = Recorder(), []
    s = SetpointStream(MODEL, PERIOD_NS, time.monotonic_ns, rec.publish, rec.check, rec.on_end,
                       on_halt=lambda halt, meta: halts.append((halt, meta)))
    a, b = np.zeros(6), np.array([0.0, 0.3, -0.3, 0.4, 0.2, -0.4])
    try:
        assert s.start_from_rest(s.generation, motion(a, b), {'stamp': 1})
        time.sleep(0.2)
        first = Halt(values={'preempted_by': 2})
        assert s.wait_applied(s.halt(first))
        gen, stop, _, meta, _ = s.snapshot()
        assert halts == [(first, {'stamp': 1})]
        # a newer request's halt, then an install before the next tick: the stream's own
        # lock (reentrant) holds the tick off between the two, the interleaving that left a
        # pre-empted request untold when the node read the running motion at the halt
        second = Halt(values={'preempted_by': 3})
        with s._cond:
            seq = s.halt(second)
            assert s.install(gen, motion(stop.end, a), {'stamp': 2}) is not None
        assert s.wait_applied(seq)
        assert halts[-1] == (second, {'stamp': 2}), halts
        assert len(halts) == 2
    finally:
        s.close()


FAVOUR_CHILD = """
import json, os, threading
from snake_planner.stream import favour_threads, realtime_priority
ready, done = threading.Event(), threading.Event()
rt = {}
def real_time():
    rt['tid'], rt['ok'] = threading.get_native_id(), realtime_priority()
    ready.set()
    done.wait()
threads = [threading.Thread(target=real_time), threading.Thread(target=done.wait)]
for t in threads:
    t.start()
ready.wait()
nice = os.nice(0)   # inherited, before favour_threads changes it
changed = favour_threads()
rows = []
for tid in os.listdir('/proc/self/task'):
    with open(f'/proc/self/task/{tid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    rows.append((int(tid), int(fields[16]), int(fields[38])))   # nice, policy
done.set()
for t in threads:
    t.join()
print(json.dumps({'rt': rt, 'changed': changed, 'rows': rows, 'nice': nice}))
"""


def test_favour_threads_renices_every_thread_but_the_real_time_one():
    """Every non-real-time thread gets nice -20 where allowed (read back from /proc)."""
    import json
    import os
    import subprocess
    import sys

    # a child process: favour_threads changes every thread of the process it runs in
    out = json.loads(subprocess.run([sys.executable, '-c', FAVOUR_CHILD], capture_output=True,
                                    text=True, timeout=60, check=True).stdout)
    rt_tid, rt_ok, rows = out['rt']['tid'], out['rt']['ok'], out['rows']
    allowed = os.geteuid() == 0 or rt_ok   # CAP_SYS_NICE allows both
    inherited = out['nice']   # the test process's nice value (./snake test may run it niced)
    assert len(rows) >= 3   # the main thread, the real-time one, a plain one
    for tid, nice, policy in rows:
        if tid == rt_tid and rt_ok:
            assert (policy, nice) == (os.SCHED_FIFO, inherited)   # left as it was
        elif allowed:
            assert (policy, nice) == (os.SCHED_OTHER, -20), (tid, nice, policy)
        else:
            assert nice == inherited
    assert out['changed'] == (len(rows) - int(rt_ok) if allowed else 0)
