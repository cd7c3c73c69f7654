"""
Test-session isolation and the suite's two phases.

Isolation: one private ROS_DOMAIN_ID per pytest process (held by a lock file until the
process ends) and localhost-only discovery, set before any rclpy.init, so parallel runs on
one machine never see each other. Child processes inherit it. Under pytest-xdist every
worker is its own process and leases its own id here (the controller holds one as well and
starts no node), so workers, other clones' suites and CI on the same machine never share a
domain.

Phases (`./snake test` runs all three, see the `snake` script): `--snake-phase parallel` keeps
the tests that tolerate a loaded machine (run under xdist), `--snake-phase serial` keeps the
timing-sensitive ones listed in SERIAL (testkit/phases.py; run afterwards, without the parallel
phase's node tests, on two workers: those of SERIAL_HEAVY are one work unit, so they run one
after another and the others beside them), `--snake-phase compute` the ROS-free files listed in
COMPUTE (run beside both at the scheduler's idle priority: this process and its workers switch
to SCHED_IDLE, and a test that starts an rclpy context, a NodeProcess or an executable of
install/ fails); the default `all` keeps every test, as a plain `python -m pytest` always did.

Counts: `--full-counts` (or SNAKE_FULL_COUNTS=1) makes the property and stress tests that
run a lighter count in the suite use their full count (`./snake bench full_counts`).
"""
import gc
import os
from pathlib import Path
import resource
import subprocess
import sys
import time

import pytest
from snake_msgs_bridge.testing.isolation import isolate_environment, lease_domain, NodeProcess
from testkit.phases import LONG_FIRST, phase_of, serial_heavy, serial_reason

_LEASE = lease_domain()
isolate_environment(_LEASE.domain_id)


def pytest_addoption(parser):
    group = parser.getgroup('snake')
    group.addoption('--snake-phase', choices=('all', 'parallel', 'serial', 'compute'),
                    default='all',
                    help='all tests (default), only those that run in parallel, only the '
                         'timing-sensitive ones (testkit/phases.py SERIAL) that ./snake test '
                         'runs without other node tests, or only the ROS-free ones (COMPUTE) '
                         'that it runs beside them at idle priority')
    group.addoption('--full-counts', action='store_true',
                    help='property and stress tests run their full counts (SNAKE_FULL_COUNTS=1)')


def _refuse_ros(*args, **kwargs):
    raise RuntimeError('ROS started in the compute phase: a test in a testkit/phases.py COMPUTE '
                       'file starts a context or a node process; move it to a file of the '
                       'parallel phase')


class _NoNodeProcesses(subprocess.Popen):
    """subprocess.Popen that refuses to start our installed executables (compute phase)."""

    def __init__(self, args, *rest, **kwargs):
        first = args if isinstance(args, (str, bytes, os.PathLike)) else next(iter(args), '')
        if str(Path(os.fsdecode(first)).resolve()).startswith(_INSTALL):
            _refuse_ros()
        super().__init__(args, *rest, **kwargs)


_INSTALL = str(Path(__file__).resolve().parent / 'install') + os.sep


def pytest_configure(config):
    if config.getoption('full_counts'):
        os.environ['SNAKE_FULL_COUNTS'] = '1'    # test modules read it when imported
    if config.getoption('snake_phase') == 'compute':
        # CPU only, on whatever the other phases leave idle (workers inherit the policy)
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
        import rclpy.context   # importing rclpy (its QoS, serialization) is fine; starting not
        rclpy.context.Context.init = _refuse_ros
        NodeProcess.__init__ = _refuse_ros
        subprocess.Popen = _NoNodeProcesses   # an executable of install/ started directly


@pytest.fixture(scope='session')
def ros_domain_id() -> int:
    return _LEASE.domain_id


def pytest_report_header(config):
    return f'ROS_DOMAIN_ID={_LEASE.domain_id} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST'


def pytest_unconfigure(config):
    _LEASE.release()


def pytest_collection_modifyitems(session, config, items):
    phase = config.getoption('snake_phase')
    keep, drop = [], []
    for item in items:
        reason = serial_reason(item.nodeid)
        if reason:
            item.add_marker(pytest.mark.serial(reason))
        if phase in ('all', phase_of(item.nodeid)):
            keep.append(item)
        else:
            drop.append(item)
    if drop:
        config.hook.pytest_deselected(items=drop)
    rank = {f: k for k, f in enumerate(LONG_FIRST)}
    # the heavy serial tests first (their work unit is then the first, see below), then the
    # longest files
    keep.sort(key=lambda item: (not serial_heavy(item.nodeid),
                                rank.get(item.nodeid.split('::', 1)[0], len(rank))))  # stable
    items[:] = keep


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config, log):
    """
    Schedule the serial phase's tests one by one, the SERIAL_HEAVY ones as one work unit.

    Those then run one after another on one worker, and each other serial test on whichever
    worker is free. (xdist's own `--dist loadgroup` does this with xdist_group marks, but
    groups nothing under pytest 9.2: pytest-dev/pytest-xdist#1386.) Other phases: xdist's
    choice (None).
    """
    if config.getoption('snake_phase') != 'serial':
        return None
    from xdist.scheduler import LoadScopeScheduling

    class SerialScheduling(LoadScopeScheduling):

        def _split_scope(self, nodeid: str) -> str:
            return 'serial_heavy' if serial_heavy(nodeid) else nodeid

    return SerialScheduling(config, log)


def pytest_collection_finish(session):
    """
    Freeze every object collection made (the test modules' imports) out of the collector.

    A process that imported the whole stack holds about 170 000 objects; a full collection of
    them took 150-240 ms here idle and about 1 s on a loaded machine, stalling every thread
    of the process: a node under test in it (and the probe's fake robot) fell silent for
    longer than a joint_state_timeout. The node executables freeze their start-up the same
    way (snake_msgs_bridge.spin.spin_node).
    """
    gc.freeze()


def _cpu_s() -> float:
    """CPU seconds (user + sys) of this process and of its children that have ended."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(
        resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """
    With SNAKE_TEST_CPU=FILE, append each test's CPU and wall seconds to FILE.<pid>.

    One line per test: node id, CPU s (this pytest process and the node processes it started
    and reaped: setup + call + teardown, a module fixture's cost in its first test), wall s.
    `python -m testkit.cpu_report FILE` sums them per file.
    """
    out = os.environ.get('SNAKE_TEST_CPU')
    if not out:
        yield
        return
    cpu, wall = _cpu_s(), time.monotonic()
    yield
    with open(f'{out}.{os.getpid()}', 'a') as f:
        f.write(f'{item.nodeid}\t{_cpu_s() - cpu:.3f}\t{time.monotonic() - wall:.3f}\n')


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Make record_property values plain Python (xdist sends reports; numpy scalars fail)."""
    outcome = yield
    report = outcome.get_result()
    plain = (str, int, float, bool, type(None))   # exactly: numpy.float64 is a float subclass
    report.user_properties = [
        (k, v if type(v) in plain else v.item() if hasattr(v, 'item') else repr(v))
        for k, v in report.user_properties]


@pytest.fixture(autouse=True)
def recordings_are_readable(request):
    """
    Check every .mcap a test left in its tmp_path once the test is over.

    Each must be a finished recording that rosbags and mcap + mcap_ros2 read alike
    (test/recording_readers.py), unless the test is marked `partial_recordings` (it makes
    unfinished files on purpose).
    """
    yield
    tmp = request.node.funcargs.get('tmp_path')
    if tmp is None or request.node.get_closest_marker('partial_recordings'):
        return
    files = sorted(Path(tmp).rglob('*.mcap'))
    if not files:
        return
    test_dir = str(Path(__file__).resolve().parent / 'test')
    if test_dir not in sys.path:
        sys.path.insert(0, test_dir)
    from recording_readers import check_recording
    for file in files:
        bag = file.parent if (file.parent / 'metadata.yaml').is_file() else file
        check_recording(bag)


def _kernel_signatures() -> set:
    """(dispatcher, signature) of every numba kernel of our modules this process holds."""
    from numba.core.registry import CPUDispatcher   # imported by the kernels, if any loaded
    held = set()
    for name, module in list(sys.modules.items()):
        if not name.startswith('snake_') or module is None:
            continue
        for attr, value in list(vars(module).items()):
            if isinstance(value, CPUDispatcher) and value.__module__ == name:
                held.update((f'{name}.{attr}', str(sig)) for sig in value.signatures)
    return held


def _warm_ups_done() -> None:
    """Wait for every kernel warm-up thread our imported modules started (compiled.WARM_UP)."""
    from snake_kinematics.kernel_warm_up import KernelWarmUp
    for name, module in list(sys.modules.items()):
        warm = getattr(module, 'WARM_UP', None) if name.startswith('snake_') else None
        if isinstance(warm, KernelWarmUp):
            warm.wait()


@pytest.fixture(autouse=True, scope='module')
def kernels_come_from_the_cache():
    """
    Fail a test module whose calls compiled a kernel signature the warm-ups do not make.

    Every kernel signature a caller can reach is compiled ahead (each kernel module's
    WARM_UP, run by `./snake setup` and at import); one more (a read-only or non-contiguous
    array, another dtype) would be compiled inside a request, about 20 s. Compared by
    signature, after the warm-ups are done, so a signature compiled once and then loaded
    from the on-disk cache by later processes is still caught. Covers this pytest process
    (the in-process nodes and cores), not node processes.
    """
    if 'numba' not in sys.modules:
        yield
        return
    _warm_ups_done()
    before = _kernel_signatures()
    yield
    _warm_ups_done()
    new = sorted(_kernel_signatures() - before)
    assert not new, f'kernel signatures compiled or loaded at run time, not by a warm-up: {new}'
