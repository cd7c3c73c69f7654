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
import os
from pathlib import Path
import random
import shutil
import signal
import subprocess
import sys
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


def _gone(pid: int) -> bool:
    """Whether process pid has ended (a zombie of the reaper counts as ended)."""
    try:
        return Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0] == 'Z'
    except (FileNotFoundError, ProcessLookupError):
        return True


@pytest.mark.skipif(shutil.which('setpriv') is None, reason="needs util-linux's setpriv")
def test_a_node_ends_when_the_process_that_started_it_is_killed(tmp_path):
    """
    SIGKILL the process that started a node: the node gets SIGTERM and stops cleanly.

    Found when a Ctrl-C of ./snake test interrupted test_demo: subprocess.run killed the
    demo on the KeyboardInterrupt, and its seven nodes (each in a session of its own) ran on
    through the whole next suite. NodeProcess now starts nodes with a parent-death signal.
    """
    log = tmp_path / 'description_node.log'
    code = ('import time\n'
            'from snake_msgs_bridge.testing.isolation import NodeProcess\n'
            f'p = NodeProcess("snake_description", "description_node", {str(log)!r})\n'
            'print(p.pid, flush=True)\n'
            'time.sleep(120)\n')
    starter = subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE, text=True)
    try:
        pid = int(starter.stdout.readline())
        deadline = time.monotonic() + 30.0
        while not _catches_sigterm(pid) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert _catches_sigterm(pid), log.read_text()
        time.sleep(0.5)                       # its node is built and spinning
    finally:
        starter.kill()
        starter.wait()
    deadline = time.monotonic() + 15.0
    while not _gone(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    if not _gone(pid):
        os.kill(pid, signal.SIGKILL)          # no orphan from a failing run
        raise AssertionError(f'node {pid} still ran 15 s after its starter was killed')
    assert 'SIGTERM' in log.read_text(), log.read_text()
