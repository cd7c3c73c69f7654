"""
System-test fixtures: installed executables started as separate processes.

They run on the process's private domain (see the top-level conftest) and are stopped with
SIGINT at teardown.
"""
import pytest
from snake_msgs_bridge.testing.isolation import NodeProcess


@pytest.fixture
def start_node(tmp_path):
    """
    Start installed nodes: start(package, executable, **kwargs) returns a NodeProcess.

    All are stopped at teardown and each must exit 0 (a clean SIGINT shutdown) unless the
    test killed it itself.
    """
    started = []

    def start(package, executable, **kwargs):
        log = tmp_path / f'{executable}-{len(started)}.log'
        proc = NodeProcess(package, executable, log, **kwargs)
        started.append(proc)
        return proc

    yield start
    failures = []
    for proc in started:
        was_alive = proc.alive()
        code = proc.stop()
        if was_alive and code != 0:
            failures.append(f'{proc.name} exited {code}:\n{proc.output()[-2000:]}')
    assert not failures, '\n'.join(failures)
