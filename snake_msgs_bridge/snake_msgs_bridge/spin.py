"""
The `main()` of every node executable: init, build the node, spin until SIGINT/SIGTERM, clean up.

Nodes stop by flag, never by an exception. rclpy's own handlers are left out
(`SignalHandlerOptions.NO`: by default rclpy turns SIGINT into a KeyboardInterrupt raised
at whatever line a callback happens to be running, e.g. halfway through a recorder's write).
Instead SIGINT and SIGTERM only set a flag (`StopRequest`); the executor returns between
callbacks once a stop is requested. So every callback that started runs to its end, then
`on_exit(node)` runs (finishing a file, say), then the node is destroyed and the context
shut down.

The executor does not wake on the clock to look at the flag. A Python signal handler runs
only when the main thread is back in Python, not while it waits inside the middleware, so
`SignalWake` has the interpreter write each signal's number to a socket
(`signal.set_wakeup_fd`: done by the C-level handler at once) that a thread blocks on; the
thread then triggers a guard condition of the node whose callback does nothing: the
SingleThreadedExecutor returns after the callback it is running, the handler runs, the
flag is seen. It also returns every `STOP_FALLBACK_S` (1 s) whatever happens. The
EventsExecutor (no guard conditions) spins in slices of `STOP_POLL_S` (its wait is C++: a
slice costs little), as does a node spun from a thread other than the main one, where no
wakeup fd can be set. A signal that comes while the node is being built, or
while stopping, is recorded the same way and never interrupts either.

The executor is the SingleThreadedExecutor, or, for a node whose main asks for it
(`events=True`: description_node, robot_node and teleop_node, each tested
under it), rclpy's EventsExecutor (rclpy.experimental: its wait and dispatch are C++,
where the SingleThreadedExecutor rebuilds a wait set in Python at every wake; measured in
docs/streaming.md, "Idle cost"), if it can run the node: not a node holding an on-demand
subscription (on_demand.py: the EventsExecutor does not consult callback groups and would
take its samples) or a guard condition (which it does not support). It is opt-in because
it is experimental in Jazzy: under the recorder (subscriptions made while spinning, each
callback draining its reader) its spin_once raised "SystemError: null argument to internal
routine". `executor_for(node, events)` makes the choice.
"""
from __future__ import annotations

import gc
import select
import signal
import socket
import threading
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from .dds_profile import use_shipped_profile
from .on_demand import is_on_demand
from .startup import pending_signal

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
STOP_POLL_S = 0.05   # slice (s) of an executor spun off the main thread (no wakeup fd there)
STOP_FALLBACK_S = 1.0   # longest wait (s) of an executor woken by signals (SignalWake)


class StartupError(ValueError):
    """A node cannot start with its parameters; spin_node logs it as FATAL and exits 1."""

    reason = 'bad_parameter'


class StopRequest:
    """
    A signal handler that only records the first stop signal (`signum`, None until one comes).

    Safe at any moment because it raises nothing and touches nothing else.
    """

    def __init__(self):
        self.signum: int | None = None

    def __call__(self, signum, frame) -> None:
        if self.signum is None:
            self.signum = signum

    @property
    def requested(self) -> bool:
        return self.signum is not None

    def name(self) -> str:
        return signal.Signals(self.signum).name if self.signum is not None else 'none'


def install_stop_handlers() -> StopRequest:
    """
    Make SIGINT and SIGTERM set a StopRequest instead of raising.

    Make SIGINT and SIGTERM set a StopRequest instead of raising (they stay so until the process
    exits, so a second signal while stopping is harmless too). From a thread other than the main
    one, where Python cannot install handlers, the request is never set.
    """
    stop = StopRequest()
    if threading.current_thread() is threading.main_thread():
        for sig in STOP_SIGNALS:
            signal.signal(sig, stop)
        if stop.signum is None:   # one that came after the imports (startup.py)
            stop.signum = pending_signal()
    return stop


def init_stoppable(args=None) -> StopRequest:
    """
    Call rclpy.init(args) with signals setting the returned StopRequest.

    rclpy.init(args) without rclpy's signal handlers, SIGINT/SIGTERM setting the returned
    StopRequest instead (installed first, so a signal during init is not lost either).
    """
    stop = install_stop_handlers()
    use_shipped_profile()   # the stack's DDS profile unless the user chose one (dds_profile)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    return stop


def events_executor_can_run(node: Node) -> bool:
    """
    Whether rclpy's EventsExecutor runs `node` as a SingleThreadedExecutor would.

    Not if it holds an on-demand subscription or a guard condition (see the module docstring).
    """
    return not any(True for _ in node.guards) and not any(
        is_on_demand(s) for s in node.subscriptions)


def executor_for(node: Node, events: bool = False, context=None):
    """
    Return a new executor for `node` (not yet added).

    The EventsExecutor if `events` is asked for and it can run the node, else the
    SingleThreadedExecutor.
    """
    if events and events_executor_can_run(node):
        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


class SignalWake:
    """
    A thread that calls `wake()` whenever a signal with a Python handler arrives.

    The interpreter's C-level handler writes the signal's number to one end of a socket
    pair (`signal.set_wakeup_fd`, main thread only) as the signal comes; the thread, blocked
    on the other end, calls `wake()`. `close()` restores the previous wakeup fd and ends
    the thread.
    """

    def __init__(self, wake: Callable[[], None]):
        self._wake = wake
        self._read, self._write = socket.socketpair()
        self._read.setblocking(False)
        self._write.setblocking(False)
        self._previous = signal.set_wakeup_fd(self._write.fileno(), warn_on_full_buffer=False)
        self._thread = threading.Thread(target=self._run, name='signal_wake', daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            select.select([self._read], [], [])
            try:
                data = self._read.recv(64)
            except BlockingIOError:
                continue
            except OSError:
                return
            if not data:   # closed
                return
            self._wake()

    def close(self) -> None:
        signal.set_wakeup_fd(self._previous)
        self._write.close()
        self._thread.join(timeout=1.0)
        self._read.close()


def spin_until_stopped(executor, stop: StopRequest, poll_s: float = STOP_POLL_S,
                       node: Node | None = None) -> None:
    """
    Spin `executor` until `stop` is requested or its context is shut down.

    A callback that has started always finishes first. A SingleThreadedExecutor spinning
    `node` on the main thread is woken by a signal (SignalWake; see the module docstring)
    and waits up to STOP_FALLBACK_S otherwise; any other spins in slices of `poll_s`.
    """
    on_main = threading.current_thread() is threading.main_thread()
    if node is not None and on_main and isinstance(executor, SingleThreadedExecutor):
        guard = node.create_guard_condition(lambda: None)   # returns spin_once, runs nothing
        waker = SignalWake(guard.trigger)
        try:
            while not stop.requested and executor.context.ok():
                executor.spin_once(timeout_sec=STOP_FALLBACK_S)
        finally:
            waker.close()
            node.destroy_guard_condition(guard)
        return
    # the EventsExecutor: slices of poll_s (its wait is C++, a wake costs ~0.2 % at 20 Hz;
    # its spin_once_until_future_complete fails in rclpy 7.1.5: "SystemError: null argument
    # to internal routine", seen under the recorder)
    while not stop.requested and executor.context.ok():
        executor.spin_once(timeout_sec=poll_s)


def spin_node(make_node: Callable[
        [], Node], args=None, fatal: tuple[type[BaseException], ...] = (),
              fatal_what: str = 'cannot start', logger_name: str = 'node',
              on_exit: Callable[[Node], None] | None = None, events: bool = False) -> None:
    """
    Run a node until SIGINT/SIGTERM, then shut down cleanly.

    rclpy.init(args) (see init_stoppable), spin `make_node()` until SIGINT/SIGTERM, then
    `on_exit(node)` (if given, e.g. finishing a file), destroy the node and shut down.
    events: spin it on the EventsExecutor if that can run it (executor_for).

    A StartupError, or an exception of a type in `fatal` (raised while building or spinning,
    e.g. an unreadable scene file), is logged as FATAL on `logger_name` — "<fatal_what>
    (<reason>): <error>", the reason being the exception's `reason` attribute or its type —
    and exits with status 1. Any other exception propagates, unless the context was already
    shut down from outside (rclpy.shutdown from another thread): then rclpy may raise it from
    a handle the shutdown invalidated while the executor was taking a message (upstream:
    ros/joint_state_publisher#117), and the node, asked to stop, has stopped.
    """
    stop = init_stoppable(args)
    node = None
    executor = None
    try:
        node = make_node()
        executor = executor_for(node, events)
        executor.add_node(node)
        # the start-up's objects (every import, the node) out of the garbage collector: a
        # full collection then scans only what was made later. With them in, one pass
        # stalled every thread of the process (idle machine: teleop_node 146 000 objects
        # 90 ms, robot_node 37 000 20 ms; loaded: ik_node 54-180 ms, planner_node's stream
        # 100 ms). No gc.collect() first: it took 0.2-3 s on the loaded test machine.
        gc.freeze()
        spin_until_stopped(executor, stop, node=node)
        if stop.requested:
            node.get_logger().info(f'{stop.name()}: stopping')
    except ExternalShutdownException:
        pass
    except (StartupError, *fatal) as e:
        reason = getattr(e, 'reason', type(e).__name__)
        rclpy.logging.get_logger(logger_name).fatal(f'{fatal_what} ({reason}): {e}')
        raise SystemExit(1) from None
    except Exception as e:
        if rclpy.ok():
            raise
        rclpy.logging.get_logger(logger_name).info(
            f'stopped while taking a message ({type(e).__name__}: {e})')
    finally:
        try:
            if node is not None and on_exit is not None:
                on_exit(node)
        finally:
            if executor is not None:
                executor.shutdown()
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
