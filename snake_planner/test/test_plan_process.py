"""
The planning child process, started as planner_node starts it: in a fresh interpreter.

The child is forked. A kernel warm-up thread (snake_kinematics / snake_planner compiled.py)
still running at the fork left its lock held forever in the child, whose first IK solve then
hung: in CI planner_node answered no plan request for 120 s. Here, in a new interpreter (the
warm-up threads start at import, as in the node), no warm-up thread may be alive at the fork,
and the child answers a plan whose tip path is checked against the description's own FK.
"""
import json
import subprocess
import sys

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
