"""System-test fixtures: installed executables started as separate processes (on the
session's private domain, see the top-level conftest), stopped with SIGINT at teardown."""
import pytest
from snake_msgs_bridge.testing.isolation import NodeProcess


@pytest.fixture
def start_node(tmp_path):
    """start_node(package, executable, **kwargs) -> NodeProcess; all are stopped at teardown
    and each must exit 0 (a clean SIGINT shutdown) unless the test killed it itself."""
    started = []

    def start(package, executable, **kwargs):
        proc = NodeProcess(package, executable, tmp_path / f'{executable}-{len(started)}.log', **kwargs)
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
