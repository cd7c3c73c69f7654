"""
planner_node's state machines without ROS: joint-state freshness, commands, jobs.

- JointStateWatch: whether /joint_states are fresh, the newest valid configuration and
  where the next motion starts (the rest pose of our last motion, or /joint_states).
  fresh -> stale when a silence longer than `timeout_s` is noticed (at a streamed setpoint:
  the motion must stop, once per silence; or while resting at our last setpoint); stale ->
  fresh at the next valid state. While stale the rest pose is forgotten and requests are
  refused.
- OwnCommands: the stamps of the setpoints this node published, so that a command on
  /snake/joint_command from another node (which moves the robot away from our rest pose)
  can be told from our own.
- Job and JobSlot: at most one plan waiting and one running; a newer request supersedes
  the waiting one (and the running one's result is not installed), a cancel marks both.
- MotionOutcome: what ended the motion a request started (pre-empted by a newer request,
  or a final stop), said once, and only after the request's answer.

Units: configurations in m or rad (model.joint_names order), silences in ns, times and
timeouts in s, stamps in ns or as (sec, nanosec).
"""

from __future__ import annotations

from collections import deque
import threading
from typing import Callable

import numpy as np


class JointStateWatch:
    """
    Freshness of /joint_states and the start of the next motion; thread-safe.

    The node feeds it every valid state it takes (`took`) and the silence its reader
    measured (ns: the longest gap between receptions since the watch was reset, or the age
    of the newest). `timeout_s` may be changed at any time (a live parameter).
    """

    def __init__(self, timeout_s: float):
        self.timeout_s = float(timeout_s)
        self._lock = threading.Lock()
        self.q: np.ndarray | None = None   # newest valid configuration
        self.q_ns: int | None = None   # its reception time (ns)
        self.speed: float | None = None   # its fastest joint (m/s or rad/s), None: unknown
        self.rest: np.ndarray | None = None   # where our last motion came to rest
        self.stale = False

    def took(self, q: np.ndarray, qd: np.ndarray | None = None,
             received_ns: int | None = None) -> bool:
        """
        Take a valid state `q`; return True when it ends a silence (they were stale).

        `qd`: its reported velocities (m/s or rad/s) or None when the state has none; the
        speed is then the finite difference from the previous state over the reception
        times `received_ns` (ns), unknown for the first state or one received at once.
        """
        q = np.asarray(q, dtype=float)
        with self._lock:
            if qd is not None and np.all(np.isfinite(qd)):
                self.speed = float(np.max(np.abs(qd), initial=0.0))
            elif (self.q is not None and received_ns is not None and self.q_ns is not None
                  and received_ns > self.q_ns):
                self.speed = float(np.max(np.abs(q - self.q), initial=0.0)
                                   / ((received_ns - self.q_ns) * 1e-9))
            else:
                self.speed = None
            self.q, self.q_ns = q, received_ns
            back, self.stale = self.stale, False
        return back

    def settled(self, speed: float) -> bool:
        """Whether the newest state shows the robot at rest (no joint faster than `speed`)."""
        with self._lock:
            return self.speed is not None and self.speed <= speed

    def silence(self, silence_ns: int | None) -> dict | None:
        """
        Return the silence's status values, None while within the timeout.

        None also when nothing was received (`silence_ns` None); else how long (s) against
        what timeout (s).
        """
        if silence_ns is None or silence_ns <= self.timeout_s * 1e9:
            return None
        return {'joint_state_age_s': silence_ns * 1e-9, 'joint_state_timeout_s': self.timeout_s}

    def refusal(self, age_s: float | None) -> dict | None:
        """
        Return the status values to refuse a request with, or None to plan it.

        Refused while the states are stale or when the newest is older than the timeout
        (`age_s`, None before any).
        """
        if self.stale or (age_s is not None and age_s > self.timeout_s):
            return {'joint_state_age_s': age_s, 'joint_state_timeout_s': self.timeout_s}
        return None

    def at_setpoint(self, silence_ns: int | None) -> dict | None:
        """
        Check at a streamed setpoint: the silence values if the motion must stop, else None.

        Values only when the states have just gone stale (once per silence); the rest pose
        is then forgotten.
        """
        values = self.silence(silence_ns)
        with self._lock:
            if values is None or self.stale:
                return None
            self.stale, self.rest = True, None
        return values

    def while_resting(self, silence_ns: int | None, foreign: bool) -> tuple[bool, dict | None]:
        """
        Check while idle at our last setpoint: (keep resting, silence values or None).

        The values come when the states have just gone stale. A stale state or a `foreign`
        command forgets the rest pose.
        """
        with self._lock:
            if self.rest is None:
                return False, None
        values = self.silence(silence_ns)
        with self._lock:
            if values is not None:
                self.stale, self.rest = True, None
                return False, values
            if foreign:
                self.rest = None
                return False, None
        return True, None

    def rested(self, q_end: np.ndarray) -> None:
        """Note that our motion came to rest at `q_end` (the next motion may start there)."""
        with self._lock:
            self.rest = np.asarray(q_end, dtype=float)

    def moving(self) -> None:
        """Note that a new motion was installed: the rest pose no longer holds."""
        with self._lock:
            self.rest = None

    def start(self, resume_tolerance: float) -> tuple[np.ndarray, str] | None:
        """
        Return where a motion from idle starts, and why; None before any valid state.

        Our rest pose when every joint of the newest state is within `resume_tolerance` of
        it ('last_setpoint'), else the newest state ('joint_states').
        """
        with self._lock:
            rest, q = self.rest, self.q
        if rest is not None and q is not None and np.all(np.abs(q - rest) <= resume_tolerance):
            return rest, 'last_setpoint'
        if q is not None:
            return q, 'joint_states'
        return None


class OwnCommands:
    """The stamps (sec, nanosec) of the last `maxlen` setpoints this node published."""

    def __init__(self, maxlen: int = 4096):
        self._order: deque = deque(maxlen=maxlen)
        self._set: set = set()
        self._lock = threading.Lock()

    def add(self, stamp: tuple[int, int]) -> None:
        with self._lock:
            if len(self._order) == self._order.maxlen:
                self._set.discard(self._order[0])
            self._order.append(stamp)
            self._set.add(stamp)

    def __contains__(self, stamp: tuple[int, int]) -> bool:
        with self._lock:
            return stamp in self._set

    def foreign(self, stamps) -> bool:
        """Return whether any of `stamps` is not ours (another node commanded the robot)."""
        return any(s not in self for s in stamps)


class Job:
    """
    One plan to run.

    Via-points P (m, (n, 3), base_link), the request stamp (ns) and its sequence number
    (the n-th request the node received), status extras, the OK reason, and the stream
    halt it waits for; `cancelled` (reason, message, values) once cancelled; `outcome`
    (and so `follow_up`) for a re-plan of a request already answered; `answer()` says
    whether its one status is still to be published.
    """

    def __init__(self, P: np.ndarray, stamp: int, seq: int, extra: dict, ok_reason: str,
                 halt_seq: int):
        self.P, self.stamp, self.seq, self.extra = P, stamp, seq, extra
        self.ok_reason, self.halt_seq = ok_reason, halt_seq
        # a re-plan's: the MotionOutcome of the motion it continues (its status says how
        # that motion ended, once: planner_node._end)
        self.outcome: MotionOutcome | None = None
        self.cancelled: tuple | None = None
        self._answered = False
        self._lock = threading.Lock()

    @property
    def follow_up(self) -> bool:
        """Whether this is a re-plan of a request already answered (its status a follow-up)."""
        return self.outcome is not None

    def answer(self) -> bool:
        """
        Return True the first time only: the job's one status may be published now.

        A job superseded or cancelled after its answer (e.g. while its plan was installed)
        is answered once.
        """
        with self._lock:
            first, self._answered = not self._answered, True
            return first


class JobSlot:
    """
    At most one job waiting and one running: a newer job supersedes the waiting one.

    `on_active(bool)` is called (under the slot's lock) whenever there comes to be, or no
    longer is, a job waiting or running.
    """

    def __init__(self):
        self._cond = threading.Condition()
        self._waiting: Job | None = None
        self._running: Job | None = None
        self._closed = False
        self.on_active = None

    def _changed(self) -> None:
        if self.on_active is not None:
            self.on_active(self._waiting is not None or self._running is not None)

    def submit(self, job: Job, superseded: Callable[[Job], None] | None = None) -> Job | None:
        """
        Queue `job`; return the waiting job it superseded, if any.

        `superseded(old)` is called with that job under the slot's lock, before `job` can be
        taken, so that its answer goes out before `job`'s: answered after the swap, a worker
        could take, plan and answer `job` first (seen on a loaded machine: the answer to the
        last of a burst of requests came before the 'superseded' of the one before it). A
        running job is marked superseded instead (its result will not be installed; the
        worker reports it when it finishes, before it takes `job`). So the newest job's
        answer comes after every older one's; among the older ones, a running job's answer
        may follow that of a waiting one submitted after it. `job` is queued even if
        `superseded` raises (the exception then propagates).
        """
        with self._cond:
            old, self._waiting = self._waiting, None
            if old is None and self._running is not None and self._running.cancelled is None:
                self._running.cancelled = ('superseded', f'superseded by the request {job.stamp}',
                                           {'superseded_by': job.stamp})
            try:
                if old is not None and superseded is not None:
                    superseded(old)
            finally:
                self._waiting = job
                self._changed()
                self._cond.notify_all()
            return old

    def take(self) -> Job | None:
        """Wait for the next job and make it the running one; None once closed."""
        with self._cond:
            self._cond.wait_for(lambda: self._waiting is not None or self._closed)
            if self._closed:
                return None
            self._running, self._waiting = self._waiting, None
            return self._running

    def done(self, job: Job) -> None:
        with self._cond:
            if self._running is job:
                self._running = None
            self._changed()

    def active(self) -> bool:
        with self._cond:
            return self._waiting is not None or self._running is not None

    def cancel(self, reason: str, message: str, values: dict) -> list:
        """
        Mark the waiting and the running job cancelled; return them.

        The worker reports each when it gets to it, with this reason.
        """
        with self._cond:
            jobs = [j for j in (self._running, self._waiting)
                    if j is not None and j.cancelled is None]
            for j in jobs:
                j.cancelled = (reason, message, values)
            return jobs

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()


PREEMPTED = 'preempted'   # how a motion ends when a newer request's halt stops it


class MotionOutcome:
    """
    What ended the motion of one request, said once and only after the request's answer.

    Thread-safe. The worker answers a request (its OK status) once its motion is installed;
    what ends that motion (a newer request's halt applied by the stream thread, a final
    stop: cancelled, stale_joint_states, obstacles_unknown) can come before that answer went
    out or after it. `end(how, say)` records the first ending only (`how`, and `say`, a
    function publishing its follow-up) and returns True when say() is due now, i.e. the
    answer is out; `answered()` marks the answer out and returns the say() of an ending
    recorded before it (due then), or None. A request that is never answered OK (superseded
    while installed, say) is never told either.
    """

    def __init__(self):
        self._lock = threading.Lock()
        self._answered = False
        self._say: Callable[[], None] | None = None
        self.ended: str | None = None   # how the motion ended (the first ending), or None

    def end(self, how: str, say: Callable[[], None]) -> bool:
        """Record the first ending; return True when its say() is due now."""
        with self._lock:
            if self.ended is not None:
                return False
            self.ended, self._say = how, say
            return self._answered

    def answered(self) -> Callable[[], None] | None:
        """Mark the answer out; return the say() of an ending that came before it, or None."""
        with self._lock:
            self._answered = True
            say, self._say = self._say, None
            return say
