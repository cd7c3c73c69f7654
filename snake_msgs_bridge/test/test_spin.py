"""
spin_node in a child process.

SIGINT/SIGTERM stop it by flag, never by an exception in a callback (a callback busy when the
signal comes runs to its end, then on_exit runs, exit 0); a StartupError is one FATAL line and exit
1, no traceback.
"""
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

FULL_COUNTS = os.environ.get('SNAKE_FULL_COUNTS') == '1'   # ./snake bench full_counts
RUNS = 5 if FULL_COUNTS else 3     # signals per (signal, executor); the second is a double one

CHILD = textwrap.dedent('''
    import sys, time
    from rclpy.node import Node
    from snake_msgs_bridge.spin import StartupError, spin_node

    log = open(sys.argv[1], 'a', buffering=1)

    class Busy(Node):
        """A timer whose callback works 30 ms between a 'begin' and an 'end' line."""
        def __init__(self):
            super().__init__('busy_node')
            if sys.argv[2] == 'bad':
                raise StartupError('mode must be one of (a, b), got bogus')
            self.k = 0
            self.create_timer(0.001, self.tick)
            if sys.argv[3] == 'single':   # a guard condition: spun by the SingleThreadedExecutor
                self.create_guard_condition(lambda: None)

        def tick(self):
            log.write(f'begin {self.k}\\n')
            t = time.perf_counter()
            while time.perf_counter() - t < 0.03:
                pass
            log.write(f'end {self.k}\\n')
            self.k += 1

    spin_node(Busy, on_exit=lambda node: log.write(f'on_exit {node.k}\\n'),
              logger_name='busy_node', events=sys.argv[3] == 'events')
''')


def _start(tmp_path, mode='good', executor='events', child=CHILD):
    log = tmp_path / 'events.txt'
    proc = subprocess.Popen([sys.executable, '-c', child, str(log), mode, executor],
                            stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, env=dict(os.environ), start_new_session=True)
    return proc, log


def _wait_for_line(log, prefix, timeout=30.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if log.exists() and any(line.startswith(prefix) for line in log.read_text().splitlines()):
            return True
        time.sleep(0.01)
    return False


@pytest.mark.parametrize('executor', ['events', 'single'])
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_signals_at_random_moments_never_cut_a_callback(tmp_path, sig, executor):
    """
    RUNS signals, each at a random moment of a run whose callbacks are busy most of the time.

    A second signal while stopping (every other run) changes nothing.
    """
    rng = __import__('random').Random(sig)
    for run in range(RUNS):
        run_dir = tmp_path / str(run)
        run_dir.mkdir()
        proc, log = _start(run_dir, executor=executor)
        assert _wait_for_line(log, 'end 2'), proc.communicate(timeout=10)[0]
        time.sleep(rng.uniform(0.0, 0.05))
        proc.send_signal(sig)
        if run % 2:
            time.sleep(rng.uniform(0.0, 0.02))
            proc.send_signal(sig)             # impatient: a second Ctrl-C
        out, _ = proc.communicate(timeout=30)
        text = out.decode(errors='replace')
        assert proc.returncode == 0, text
        assert 'Traceback' not in text and 'KeyboardInterrupt' not in text, text
        lines = log.read_text().splitlines()
        assert lines[-1].startswith('on_exit'), lines[-3:]
        body = lines[:-1]
        pairs = [f'{w} {k}' for k in range(len(body) // 2) for w in ('begin', 'end')]
        assert body == pairs, body[-4:]
        assert lines[-1] == f'on_exit {len(body) // 2}'


def test_startup_error_is_one_fatal_line_and_exit_1(tmp_path):
    proc, _ = _start(tmp_path, 'bad')
    out, _ = proc.communicate(timeout=30)
    text = out.decode(errors='replace')
    assert proc.returncode == 1, text
    assert 'Traceback' not in text
    fatal = [line for line in text.splitlines() if '[FATAL]' in line]
    assert len(fatal) == 1, text
    assert 'cannot start (bad_parameter): mode must be one of' in fatal[0], text


IDLE_CHILD = textwrap.dedent('''
    import sys, time
    from rclpy.node import Node
    import snake_msgs_bridge.spin as spin

    spin.STOP_FALLBACK_S = 60.0   # a stop must come from the signal, not from a time-out
    log = open(sys.argv[1], 'a', buffering=1)

    class Idle(Node):
        """Nothing to do: the executor waits in the middleware until the signal."""
        def __init__(self):
            super().__init__('idle_node')
            if sys.argv[3] == 'single':
                self.create_guard_condition(lambda: None)
            log.write('ready\\n')

    spin.spin_node(Idle, on_exit=lambda node: log.write(f'on_exit {time.monotonic()}\\n'),
                   logger_name='idle_node', events=sys.argv[3] == 'events')
''')


@pytest.mark.parametrize('executor', ['events', 'single'])
def test_an_idle_node_stops_at_the_signal_not_at_a_time_out(tmp_path, executor):
    """
    Stop an idle node by SIGTERM with the fallback time-out set to 60 s.

    The SingleThreadedExecutor is woken by the signal itself (SignalWake); the
    EventsExecutor spins in 50 ms slices.
    """
    proc, log = _start(tmp_path, executor=executor, child=IDLE_CHILD)
    assert _wait_for_line(log, 'ready'), proc.communicate(timeout=10)[0]
    time.sleep(0.5)   # spinning by now
    sent = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out.decode(errors='replace')
    stopped = float(log.read_text().splitlines()[-1].split()[1])
    assert stopped - sent < 10.0, stopped - sent   # the fallback would be 60 s
