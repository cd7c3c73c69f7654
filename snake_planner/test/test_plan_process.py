"""
The planning child process, started as planner_node starts it: in a fresh interpreter.

The child is forked. A kernel warm-up thread (snake_kinematics / snake_planner compiled.py)
still running at the fork left its lock held forever in the child, whose first IK solve then
hung: in CI planner_node answered no plan request for 120 s. Here, in a new interpreter (the
warm-up threads start at import, as in the node), no warm-up thread may be alive at the fork,
and the child answers a plan whose tip path is checked against the description's own FK.
A child that never answers is dumped (its stacks on its stderr), killed and replaced when
the caller's timeout passes, and the next plan is served.
"""
import json
import multiprocessing
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from snake_description import default_model
from snake_description.kinematics import tip_position
from snake_description.paths import paper_circle
from snake_planner.planning import PlannerOptions

CHILD = r"""
import json, os, threading, time
alive = []
os.register_at_fork(before=lambda: alive.append(
    sorted(t.name for t in threading.enumerate() if t.is_alive() and t.name != 'MainThread')))
import numpy as np
from snake_description import default_model
from snake_description.kinematics import tip_position
from snake_description.paths import paper_circle
from snake_planner.plan_process import PlanProcess
from snake_planner.planning import PlannerOptions

model = default_model()
proc = PlanProcess(None, 0.002, PlannerOptions(), 'smooth')
t0 = time.monotonic()
P = paper_circle(4)
result, timed = proc.plan((), np.zeros(model.n_joints), P, 0.002, PlannerOptions(), 'smooth')
seconds = time.monotonic() - t0
proc.close()
tips = [tip_position(model, q).tolist() for q in result.waypoints[result.via_index]]
print(json.dumps({'alive_at_fork': alive, 'seconds': seconds, 'tips': tips, 'P': P.tolist()}))
"""


def test_fresh_node_forks_its_planning_child_with_no_warm_up_running():
    try:   # about 12 s on the 2-core machine, quiet (most of it importing)
        run = subprocess.run([sys.executable, '-c', CHILD], capture_output=True, text=True,
                             timeout=150)
    except subprocess.TimeoutExpired as e:
        raise AssertionError(f'the planning child answered no plan in {e.timeout} s') from None
    assert run.returncode == 0, run.stderr[-2000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert out['alive_at_fork'] == [[]], out['alive_at_fork']
    assert len(out['tips']) == len(out['P'])
    for tip, p in zip(out['tips'], out['P']):
        assert max(abs(a - b) for a, b in zip(tip, p)) < 1e-3, (tip, p)


def _stuck_plan(real):
    """planning.plan, except that a first via-point at x = 123 m never returns (a hung child)."""
    def plan(world, start, P, options):
        if P[0][0] == 123.0:
            while True:
                time.sleep(0.05)
        return real(world, start, P, options)
    return plan


def test_a_hung_child_is_dumped_replaced_and_the_next_plan_is_served(monkeypatch, capfd):
    from snake_planner import planning
    from snake_planner.plan_process import PlanProcess, PlanTimeout

    # the child is forked from this process: it runs the patched planning.plan
    monkeypatch.setattr(planning, 'plan', _stuck_plan(planning.plan))
    model = default_model()
    before = set(multiprocessing.active_children())
    proc = PlanProcess(None, 0.002, PlannerOptions(), 'stop_at_via_points')
    try:
        first, = (p.pid for p in multiprocessing.active_children() if p not in before)
        t0 = time.monotonic()
        with pytest.raises(PlanTimeout) as e:
            proc.plan((), np.zeros(6), np.array([[123.0, 0.0, 0.0]]), 0.002, PlannerOptions(),
                      'stop_at_via_points', timeout_s=2.0)
        assert 2.0 <= time.monotonic() - t0 < 10.0 and e.value.timeout_s == 2.0
        assert proc.restarts == 1 and [p.pid for p in multiprocessing.active_children()
                                       if p not in before and p.pid != first]
        with pytest.raises(ProcessLookupError):
            os.kill(first, 0)   # the stuck child is gone (reaped)
        # where it was stuck: faulthandler's dump on the child's stderr
        err = capfd.readouterr().err
        assert 'Current thread' in err or 'Thread 0x' in err, err[-2000:]
        assert 'in plan' in err and '_serve' in err, err[-2000:]
        # the new child plans the next request; its tip path checked by the description's FK
        P = paper_circle(4)
        result, _ = proc.plan((), np.zeros(6), P, 0.002, PlannerOptions(), 'stop_at_via_points',
                              timeout_s=60.0)
        tips = np.array([tip_position(model, q) for q in result.waypoints[result.via_index]])
        assert np.abs(tips - P).max() < 1e-3
    finally:
        proc.close()


ORPHAN = r"""
import signal, sys, time
from snake_planner.plan_process import PlanProcess
from snake_planner.planning import PlannerOptions
signal.signal(signal.SIGINT, lambda *a: None)     # the node's handlers, inherited by the fork
signal.signal(signal.SIGTERM, lambda *a: None)
proc = PlanProcess(None, 0.002, PlannerOptions(), 'stop_at_via_points')
print(proc._proc.pid, flush=True)
time.sleep(120)
"""


def _alive(pid: int) -> bool:
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except FileNotFoundError:
        return False


def _catches(pid: int, sig: int) -> bool:
    """Whether process pid has a handler for sig (/proc SigCgt)."""
    with open(f'/proc/{pid}/status') as f:
        caught = next(int(ln.split()[1], 16) for ln in f if ln.startswith('SigCgt:'))
    return bool(caught >> (sig - 1) & 1)


def _gone_within(pid: int, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if not _alive(pid):
            return True
        time.sleep(0.05)
    return False


def test_the_child_ends_when_its_parent_is_killed_and_on_sigterm():
    """
    SIGKILL to the parent (planner_node) ends the child too; SIGTERM ends a child directly.

    Found by driving the stack: the fork kept the parent's end of the pipe open in the child
    and the parent's signal handlers, so a killed planner_node left its child running for
    good, deaf to SIGTERM and SIGINT.
    """
    for how in ('kill the parent', 'sigterm the child'):
        parent = subprocess.Popen([sys.executable, '-c', ORPHAN], stdout=subprocess.PIPE,
                                  text=True)
        try:
            child = int(parent.stdout.readline())
            deadline = time.monotonic() + 30.0   # the fork's handlers, until the child resets them
            while _catches(child, signal.SIGTERM) and time.monotonic() < deadline:
                time.sleep(0.01)
            assert _alive(child) and not _catches(child, signal.SIGTERM)
            if how == 'kill the parent':
                parent.kill()
                parent.wait(10)
            else:
                os.kill(child, signal.SIGTERM)
            assert _gone_within(child, 10.0), how
        finally:
            parent.kill()
            parent.wait(10)
            if _alive(child):
                os.kill(child, signal.SIGKILL)


DEAD_CHILD = r"""
import json, os, signal, time
import numpy as np
from snake_description import default_model
from snake_description.kinematics import tip_position
from snake_description.paths import paper_circle
from snake_planner.plan_process import PlanProcess
from snake_planner.planning import PlannerOptions
model = default_model()
proc = PlanProcess(None, 0.002, PlannerOptions(), 'stop_at_via_points')
P = paper_circle(3)
first = proc._proc.pid
os.kill(first, signal.SIGKILL)
proc._proc.join(10)
try:
    proc.plan((), np.zeros(6), P, 0.002, PlannerOptions(), 'stop_at_via_points', timeout_s=60)
    died = None
except RuntimeError as e:
    died = str(e)
result, timed = proc.plan((), np.zeros(6), P, 0.002, PlannerOptions(), 'stop_at_via_points',
                          timeout_s=60)
print(json.dumps({'died': died, 'new_child': proc._proc.pid != first,
                  'served': bool(np.allclose(tip_position(model, result.waypoints[-1]), P[-1],
                                             atol=1e-9))}))
proc.close()
"""


def test_a_dead_child_is_reported_and_replaced():
    """A child killed from outside: that plan says the child died, the next one is served."""
    out = json.loads(subprocess.run([sys.executable, '-c', DEAD_CHILD], capture_output=True,
                                    text=True, timeout=120, check=True).stdout)
    assert out['died'] and 'the planning child died' in out['died'], out
    assert out['new_child'] and out['served'], out
