"""
Planning in a child process (no rclpy).

Plan() + smooth.timed_plan() run there, so the planner node's setpoint stream never waits for the
GIL behind them.

Measured on the 2-core test machine (bench/streaming.py): with the planning in a thread of
the streaming process, the stream thread waited up to 70-100 ms for the GIL (C extensions
in the collision checks and spline fits hold it) even with sys.setswitchinterval(2e-4);
in a child process the stream keeps its period. The child is forked (it starts at once,
with the modules already imported; 'spawn' took 3-10 s to import them on a loaded machine,
delaying the first plan). The fork happens while DDS threads run in the parent; the child
only runs this module's loop (numpy, coal, pinocchio, numba: no rclpy, no DDS, no logging
through rcutils), so no lock those threads might hold is ever taken in it. The kernel
warm-up threads (snake_kinematics.compiled, snake_planner.compiled) are waited for before
the fork: a lock one of them held at the fork stays held forever in the child (its planning
hung at its first IK solve, seen in CI: no plan answered for 120 s). It exits when its pipe
closes (also when the node is killed: the read fails).

A plan that takes longer than the caller's timeout raises PlanTimeout: the child first
writes every thread's stack to its stderr (faulthandler on SIGUSR1: where it was stuck), is
then killed and a new one forked, so the next request is served (once, in a loaded test
run, a child answered 8 requests and then never the 9th; its cause is not known).

Obstacle sets are sent only when they change (by identity of the tuple sent last).
Times in s, lengths in m, configurations ordered as model.joint_names.
"""

from __future__ import annotations

import dataclasses
import faulthandler
import multiprocessing
import os
import signal
import threading
import time
import warnings

import numpy as np
from snake_kinematics import compiled as ik_kernels

from . import compiled as planner_kernels
from .planning import PlannerOptions, PlanningError


class PlanTimeout(RuntimeError):
    """The child did not answer within the timeout (s); it was replaced by a new one."""

    def __init__(self, timeout_s: float):
        super().__init__(f'the planning child did not answer within {timeout_s:g} s '
                         '(plan_timeout); its stacks are in the log, a new child serves the '
                         'next request')
        self.timeout_s = timeout_s


class Refusal(Exception):
    """A smooth.SmoothError as sent back from the child: its reason and message."""

    def __init__(self, reason: str, message: str):
        super().__init__(reason, message)
        self.reason = reason
        self.message = message

    def __str__(self) -> str:
        return self.message


def _bind_to_parent(parent_end, parent_pid: int, death_signal: bool) -> None:
    """
    Make the forked child end with its parent, however the parent ends.

    The fork copied the parent's end of the pipe: closed here, or the child's read never
    sees the end of the pipe when the parent dies (a planner_node killed with SIGKILL left
    its child running). On Linux, where the fork came from the parent's main thread, the
    kernel also sends the child SIGKILL when the parent dies (PR_SET_PDEATHSIG, `death_signal`:
    it fires when the forking *thread* ends, so a child forked by another thread, e.g. the
    planner_worker after a timeout, relies on the closed pipe alone). The parent's signal
    handlers (spin_node's stop flag, which
    nothing reads here) are reset: SIGTERM ends the child, SIGINT is left to the parent
    (Ctrl-C reaches the whole process group; the parent stops, then the child).
    """
    parent_end.close()
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if death_signal:
        try:
            import ctypes
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)   # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass   # not Linux: the closed pipe still ends the child's loop
    if os.getppid() != parent_pid:   # the parent died before the death signal was set
        os._exit(0)


def _serve(conn, parent_end, parent_pid: int, death_signal: bool, model_file, margin: float,
           options: PlannerOptions, profile: str) -> None:
    _bind_to_parent(parent_end, parent_pid, death_signal)
    from snake_description.kinematics import tip_position
    from snake_description.model import load_model

    from .collision import CollisionWorld
    from .planning import plan
    from .smooth import timed_plan

    faulthandler.register(signal.SIGUSR1, all_threads=True)   # PlanProcess.plan's timeout
    model = load_model(model_file)
    world = CollisionWorld(model, (), margin=margin)
    if profile == 'smooth':   # smooth.curve fits with scipy.interpolate (0.85 s to import)
        import scipy.interpolate  # noqa: F401
    try:  # warm up (first-call costs) before the first request needs it
        plan(
            world,
            np.zeros(model.n_joints),
            np.array([tip_position(model, np.zeros(model.n_joints))]),
            options,
        )
    except Exception:
        pass
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        obstacles, start, P, job_margin, options, profile = job
        if obstacles is not None or job_margin != margin:   # the live margin, or new obstacles
            margin = job_margin
            world = CollisionWorld(model, world.obstacles if obstacles is None else obstacles,
                                   margin=margin)
        try:
            result = plan(world, start, P, options)
            timed = timed_plan(world, result, profile, options.speed_scale)
            if (
                timed.refused is not None
            ):  # SmoothError does not unpickle: send what the node reads
                timed = dataclasses.replace(
                    timed, refused=Refusal(timed.refused.reason, str(timed.refused))
                )
            reply = ('ok', result, timed)
        except PlanningError as e:
            reply = (
                'planning_error',
                e.reason,
                str(e),
                e.via_index,
                e.link,
                e.obstacle,
                e.best_clearance_m,
            )
        except Exception as e:  # reported to the node, which reports it on the status topic
            reply = ('exception', type(e).__name__, str(e))
        try:
            conn.send(reply)
        except (EOFError, OSError):
            return


class PlanProcess:
    """
    A planning child process; plan() blocks the calling thread (not the GIL) until it answers.

    One caller at a time.
    """

    def __init__(
        self, model_file: str | None, margin: float, options: PlannerOptions, profile: str
    ):
        self._args = (model_file, margin, options, profile)
        self._lock = threading.Lock()
        self.restarts = 0   # children replaced after a timeout
        self._start()

    def _start(self) -> None:
        # no warm-up thread may hold a lock at the fork (module doc); the child needs both
        ik_kernels.wait_warm()
        planner_kernels.wait_warm()
        ctx = multiprocessing.get_context('fork')
        self._conn, child = ctx.Pipe()
        main = threading.current_thread() is threading.main_thread()
        self._proc = ctx.Process(target=_serve,
                                 args=(child, self._conn, os.getpid(), main, *self._args),
                                 name='planner_child', daemon=True)
        # forking a process that runs DDS threads: see the module doc
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', DeprecationWarning)
            self._proc.start()
        child.close()
        self._sent = None

    def _replace(self) -> None:
        """Dump the stuck child's stacks to its stderr, kill it and fork a new one."""
        if self._proc.is_alive():
            try:
                os.kill(self._proc.pid, signal.SIGUSR1)
                time.sleep(0.5)   # faulthandler writes from its signal handler
            except OSError:
                pass
        self._proc.kill()
        self._proc.join(timeout=2.0)
        self._conn.close()
        self.restarts += 1
        self._start()

    def plan(self, obstacles: tuple, start: np.ndarray, P: np.ndarray, margin: float,
             options: PlannerOptions, profile: str, timeout_s: float | None = None):
        """
        Plan from `start` through P among `obstacles` in the child.

        Returns (planning.Plan, smooth.TimedPlan), with the node's current (live)
        `margin` (m), `options` and `profile`; raises PlanningError as planning.plan does,
        PlanTimeout when no answer came within `timeout_s` s (None: wait for good),
        RuntimeError if the child failed.
        """
        with self._lock:
            send = None if obstacles is self._sent else obstacles
            try:
                self._conn.send((send, np.asarray(start, dtype=float),
                                 np.asarray(P, dtype=float), float(margin), options,
                                 str(profile)))
                self._sent = obstacles
                if timeout_s is not None and not self._conn.poll(timeout_s):
                    self._replace()
                    raise PlanTimeout(timeout_s)
                reply = self._conn.recv()
            except (EOFError, OSError) as e:   # the child died (killed, out of memory)
                code = self._proc.exitcode
                self._replace()
                raise RuntimeError(f'the planning child died ({type(e).__name__}, exit code '
                                   f'{code}); a new one serves the next request') from None
        if reply[0] == 'ok':
            return reply[1], reply[2]
        if reply[0] == 'planning_error':
            _, reason, message, via_index, link, obstacle, best = reply
            raise PlanningError(reason, message, via_index, link, obstacle, best)
        raise RuntimeError(f'planning child failed ({reply[1]}): {reply[2]}')

    def close(self) -> None:
        try:
            self._conn.send(None)
        except (OSError, EOFError):
            pass
        self._proc.join(timeout=2.0)
        if self._proc.is_alive():
            self._proc.terminate()
        self._conn.close()
