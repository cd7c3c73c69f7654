"""
SIGINT at random moments of an installed node's start-up (system test, real processes).

Found by driving the stack: a Ctrl-C in the first 0.3-1.0 s of a node's life (its imports,
before spin_node's handlers) gave a KeyboardInterrupt traceback and exit status -2. The
executables now start through snake_msgs_bridge.startup, which records the signal from the
first line: every stop, whenever it comes, must exit 0 without a traceback and say why.

The window left is the interpreter's own start and the console script's entry-point lookup
(0.10-0.15 s measured here, before any of our code runs): a signal then is Python's default
KeyboardInterrupt, as for any Python program. So each stop here is timed from the moment
startup.py's handlers are in (its SIGTERM handler shows in /proc/PID/status SigCgt).
"""
from pathlib import Path
import random
import signal
import time

import pytest
from snake_msgs_bridge.testing.isolation import NodeProcess

pytestmark = pytest.mark.system

#: (package, executable, params): the heaviest imports (numba kernels, pinocchio) and a light one
NODES = [('snake_planner', 'teleop_node', {}), ('snake_kinematics', 'ik_node', {}),
         ('snake_dynamics', 'robot_node', {}),
         # not spin_node's: rclpy's own handlers once it runs (a loop: it never ends by itself)
         ('snake_msgs_bridge', 'replayer',
          {'file': str(Path(__file__).parent / 'data' / 'ik_queries.mcap'), 'loop': True})]


def _catches_sigterm(pid: int) -> bool:
    """Whether process pid has a SIGTERM handler (startup.py's, then spin_node's)."""
    try:
        with open(f'/proc/{pid}/status') as f:
            caught = next(int(ln.split()[1], 16) for ln in f if ln.startswith('SigCgt:'))
    except (FileNotFoundError, StopIteration):
        return False
    return bool(caught >> (15 - 1) & 1)


@pytest.mark.parametrize('package, executable, params', NODES, ids=[n[1] for n in NODES])
def test_sigint_during_start_up_stops_cleanly(package, executable, params, tmp_path):
    seed = random.randrange(1 << 30)
    print(f'seed {seed}')                          # -s shows it; the failure message too
    rng = random.Random(seed)
    # one at once (inside the imports on any machine), two at random over the start-up
    delays = [0.0, rng.uniform(0.0, 0.8), rng.uniform(0.8, 2.0)]
    for k, delay in enumerate(delays):
        proc = NodeProcess(package, executable, tmp_path / f'{executable}_{k}.log', params=params)
        try:
            deadline = time.monotonic() + 30.0
            while not _catches_sigterm(proc.pid) and time.monotonic() < deadline:
                time.sleep(0.002)
            assert _catches_sigterm(proc.pid), proc.output()
            time.sleep(delay)
            proc.proc.send_signal(signal.SIGINT)
            code = proc.proc.wait(30.0)
        finally:
            proc.stop()
        out = proc.output()
        assert code == 0 and 'Traceback' not in out, (seed, delay, code, out[-3000:])
        assert 'SIGINT during start-up: stopping' in out or ': stopping' in out, (
            delay, out[-2000:])
        if k == 0:   # at once: inside the imports (0.5 s and more), said as such
            assert 'SIGINT during start-up: stopping' in out, out[-2000:]
