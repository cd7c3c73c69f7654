"""
A setpoint stream with its own thread.

A motion evaluated every period, switched at setpoint boundaries (no rclpy; planner_node gives it a
clock and a publisher).

- The thread sleeps to an absolute grid of `period_ns` (monotonic clock) while a motion
  runs or is held, and blocks on a condition while idle (no work, no wake-ups), except
  for an optional `watch` callback every watch period (cheap input checks while idle).
- Every tick: `check(now)` (the node's input checks; it may return a halt), then a halt
  asked for since the last tick is applied: the motion is replaced by `motion.stop_at(t)`
  (timing.Trajectory, smooth.SmoothTrajectory or smooth.Chain: same position and velocity
  at t, at rest within the acceleration limits afterwards), re-based to this tick. Then
  the setpoint at t = now - t0 is published.
- `install(generation, motion)`: a planned motion replaces the stop it was planned from.
  While the stop still runs, the new motion is `then(stop, motion)` on the stop's clock
  (identical to the stop until its end, so continuous in position and velocity); once
  the stop has ended (the stream held its rest pose meanwhile), the motion starts at the
  last setpoint's time (continuous: both at rest there). A halt applied after the plan
  began makes its generation stale: install refuses it (superseded).
- `on_halt(halt, meta)` (optional) is called from the stream thread each time a halt is
  applied, after that tick's setpoint, with the meta of the motion it stopped.
- When a motion has ended: while a plan is pending (`busy`) the rest pose is streamed on;
  else the stream stops and `on_end(halt, meta, q_end)` is called (halt None for a motion
  run to its end, else the Halt the final stop came from; meta: what the node attached to
  the last motion installed, kept through its stop).
Times: node-clock ns (stamps and motion time), s for motion time.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import os
import threading
import time
from typing import Callable

import numpy as np

from .smooth import then


@dataclass
class Halt:
    """
    Why the stream stops.

    Reason (None: a pre-emption, the motion goes on after a plan), values for the report, final:
    stop sending once at rest even while a plan is pending.
    """

    reason: str | None = None
    values: dict = field(default_factory=dict)
    final: bool = False
    # filled in by the stream: when the stop began (ns), where (q), how long it took (s)
    # and the largest joint travel during it (m or rad)
    started_ns: int = 0
    q_start: np.ndarray | None = None
    duration_s: float = 0.0
    distance: float = 0.0


def realtime_priority(priority: int = 10) -> bool:
    """
    Give the calling thread the SCHED_FIFO priority `priority` where allowed.

    Linux, needs root or CAP_SYS_NICE; False, leaving it as it was, where that is not
    allowed. The stream thread sleeps between setpoints, so it cannot starve the machine.
    """
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return True
    except (AttributeError, OSError):
        return False


def favour_threads(nice: int = -20) -> int:
    """
    Give every thread of this process not under a real-time policy the nice value `nice`.

    Linux (/proc/self/task), needs root or CAP_SYS_NICE for a negative value; returns how
    many threads were changed (0 where that is not allowed). Meant for a process whose
    real-time stream thread needs what the others hold: the GIL (a Python thread the OS
    descheduled while holding it stalls the stream until it runs again) and the DDS
    reader's and writer's locks (Fast DDS' own threads). A nice thread is still scheduled
    fairly, so unlike a real-time policy it cannot starve the machine. Threads started
    later inherit the nice value of the thread that starts them.
    """
    changed = 0
    try:
        tids = [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        return 0
    for tid in tids:
        try:
            if os.sched_getscheduler(tid) in (os.SCHED_FIFO, os.SCHED_RR):
                continue
            os.setpriority(os.PRIO_PROCESS, tid, nice)
            changed += 1
        except (AttributeError, OSError):
            pass   # not allowed, or the thread has ended
    return changed


class SetpointStream:

    def __init__(
        self,
        model,
        period_ns: int,
        now_ns: Callable[[], int],
        publish: Callable[[int, np.ndarray, np.ndarray], None],
        check: Callable[[int], Halt | None],
        on_end: Callable,
        name: str = 'setpoint_stream',
        on_halt: Callable | None = None,
    ):
        self.model = model
        self.period_ns = int(period_ns)
        self._now_ns, self._publish, self._check, self._on_end = now_ns, publish, check, on_end
        self._on_halt = on_halt
        self._cond = threading.Condition()
        self.motion = None
        self.meta = None  # what the node attached to the motion (None for a stop)
        self.t0_ns = 0
        self.last_ns: int | None = None  # stamp of the last setpoint published
        self.generation = 0  # bumped by every halt applied and every install
        self._halt: Halt | None = None
        self._halt_seq = 0  # halts asked for
        self._applied_seq = 0  # halts applied by a tick
        self._stopping: Halt | None = None  # the halt the running stop came from
        self.busy = False  # a plan is pending: hold the rest pose after a stop
        self._watch: tuple[Callable[[], bool], float] | None = None
        self._closed = False
        self.ticks = 0
        self.realtime = False  # whether the stream thread got a real-time priority
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    # --- called from other threads ------------------------------------------------------

    @property
    def streaming(self) -> bool:
        return self.motion is not None

    def halt(self, halt: Halt | None = None) -> int:
        """
        Ask the next tick to bring the running motion to rest (a no-op when idle).

        Returns the halt's sequence number for wait_applied(). A final halt is not replaced by a
        later pre-emption.
        """
        with self._cond:
            self._halt_seq += 1
            halt = halt or Halt()
            if self._halt is None or halt.final or not self._halt.final:
                self._halt = halt
            if self.motion is None:
                self._halt, self._applied_seq = None, self._halt_seq
            self._cond.notify_all()
            return self._halt_seq

    def wait_applied(self, seq: int, timeout: float = 5.0) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: self._applied_seq >= seq or self._closed, timeout)

    def start_from_rest(self, generation: int, motion, meta) -> bool:
        """
        Start `motion` from idle (at the next tick).

        False when the stream is no longer in the state `generation` was read in.
        """
        with self._cond:
            if generation != self.generation or self.motion is not None:
                return False
            self._set(motion, self._now_ns(), meta)
            self._cond.notify_all()
            return True

    def install(self, generation: int, motion, meta) -> float | None:
        """
        Replace the stop running (or ended and held) since `generation` by `then(stop, motion)`.

        Returns when `motion` starts on the stream's new clock (s), or None (nothing changed) when
        another halt or plan came in between.
        """
        with self._cond:
            if generation != self.generation or self.motion is None:
                return None
            stop = self.motion
            last = self.last_ns if self.last_ns is not None else self.t0_ns
            if (last - self.t0_ns) * 1e-9 < stop.duration:
                self._set(then(stop, motion), self.t0_ns, meta)
                offset = stop.duration
            else:
                self._set(motion, last, meta)
                offset = 0.0
            self._stopping = None
            self._cond.notify_all()
            return offset

    def snapshot(self):
        """Return (generation, motion, t0_ns, meta, stopping halt), read together."""
        with self._cond:
            return self.generation, self.motion, self.t0_ns, self.meta, self._stopping

    def set_busy(self, busy: bool) -> None:
        with self._cond:
            self.busy = busy
            self._cond.notify_all()

    def watch(self, callback: Callable[[], bool] | None, period_s: float = 0.1) -> None:
        """While idle, call `callback()` every period_s until it returns False (None: stop)."""
        with self._cond:
            self._watch = None if callback is None else (callback, period_s)
            self._cond.notify_all()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)

    # --- the stream thread --------------------------------------------------------------

    def _set(self, motion, t0_ns: int, meta) -> None:
        self.motion, self.t0_ns, self.meta = motion, t0_ns, meta
        self.generation += 1

    def _run(self) -> None:
        self.realtime = realtime_priority()
        next_ns = None
        while True:
            watch = None
            with self._cond:
                while not self._closed and self.motion is None:
                    next_ns = None
                    if self._watch is not None:
                        watch = self._watch
                        break
                    self._cond.wait()
                if self._closed:
                    return
            if watch is not None:
                keep = watch[0]()
                with self._cond:
                    if not keep and self._watch is watch:
                        self._watch = None
                    if self._watch is not None and self.motion is None and not self._closed:
                        self._cond.wait(self._watch[1])
                continue
            mono = time.monotonic_ns()
            if next_ns is None:
                next_ns = mono
            elif mono < next_ns:
                time.sleep((next_ns - mono) * 1e-9)
            self._tick()
            # the next grid instant after now: a late tick is not caught up with a burst
            mono = time.monotonic_ns()
            next_ns += self.period_ns
            if next_ns <= mono:
                next_ns += ((mono - next_ns) // self.period_ns + 1) * self.period_ns

    def _tick(self) -> None:
        ended = applied = None
        now = self._now_ns()
        halt = self._check(now)
        with self._cond:
            if self.motion is None:
                return
            if halt is not None and (self._stopping is None or not self._stopping.final):
                if self._halt is None or not self._halt.final:
                    self._halt = halt
                self._halt_seq += 1
            t = (now - self.t0_ns) * 1e-9
            motion = self.motion
            q, qd, _ = motion.evaluate(
                np.array([t])
            )  # a stop starts at this position and velocity
            # this sample is the stream's last from here on, although it is published after the
            # lock is released: an install() in between starts its motion after it (it used to
            # see the previous stamp, so the new motion began one period early: an
            # acceleration step of up to twice the limit in the stamped stream)
            self.last_ns = now
            if self._halt is not None:
                stop = self.motion.stop_at(t, self.model)
                self._set(stop, now, self.meta)
                self._stopping, self._halt = self._halt, None
                self._stopping.started_ns, self._stopping.q_start = now, np.array(
                    stop.start, dtype=float
                )
                self._applied_seq = self._halt_seq
                self._cond.notify_all()
                applied = (self._stopping, self.meta)
        self._publish(now, q[0], qd[0])
        if applied is not None and self._on_halt is not None:
            self._on_halt(*applied)
        with self._cond:
            self.ticks += 1
            if self.motion is motion and t >= motion.duration:  # (a halt just applied replaced it)
                final = self._stopping is not None and self._stopping.final
                if not self.busy or final:
                    if self._stopping is not None and self._stopping.q_start is not None:
                        self._stopping.duration_s = (now - self._stopping.started_ns) * 1e-9
                        self._stopping.distance = float(
                            np.max(np.abs(q[0] - self._stopping.q_start))
                        )
                    ended = (self._stopping, self.meta, q[0])
                    self.motion, self.meta, self._stopping = None, None, None
                    self.generation += 1
                    self._cond.notify_all()
        if ended is not None:
            stopping, meta, q_end = ended
            self._on_end(stopping, meta, q_end)
