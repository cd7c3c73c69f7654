"""KernelWarmUp: once per process, on a thread or the caller's, errors passed on."""
import threading
import time

import pytest
from snake_kinematics.kernel_warm_up import KernelWarmUp


def test_runs_once_whoever_asks_first():
    calls = []
    warm = KernelWarmUp(lambda: (calls.append(threading.current_thread().name),
                                 time.sleep(0.05)), 'test-warm-up')
    warm.start()
    warm.start()   # a second start is a no-op
    seconds = warm.wait()
    assert calls == ['test-warm-up']
    assert seconds >= 0.05
    assert warm.run() == seconds and warm.wait() == seconds and calls == ['test-warm-up']


def test_wait_without_a_thread_runs_on_the_caller():
    calls = []
    warm = KernelWarmUp(lambda: calls.append(threading.current_thread().name), 'unused-name')
    warm.wait()
    assert calls == [threading.current_thread().name]
    warm.start()   # already ran: no thread
    assert calls == [threading.current_thread().name]


def test_a_failed_warm_up_is_raised_by_wait():
    def fail():
        raise RuntimeError('no compiler')
    warm = KernelWarmUp(fail, 'failing-warm-up')
    warm.start()
    with pytest.raises(RuntimeError, match='no compiler'):
        warm.wait()


def test_no_warm_up_thread_alive_after_wait():
    warm = KernelWarmUp(lambda: time.sleep(0.1), 'short-lived-warm-up')
    warm.start()
    warm.wait()
    assert 'short-lived-warm-up' not in {t.name for t in threading.enumerate()}
