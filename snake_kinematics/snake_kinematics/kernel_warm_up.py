"""
Compile (or load from numba's on-disk cache) a module's kernels once per process, ahead of use.

`KernelWarmUp(compile_all, name)` wraps a function that calls every compiled entry of a module
once with the argument types its callers pass:

- `run()` does that on the calling thread (once per process; later calls return at once) and
  returns the seconds it took;
- `start()` runs it on a daemon thread named `name` (at import of the module's first user), so
  a node has its kernels before its first request;
- `wait()` blocks until they are ready (running them itself if no thread was started) and
  raises what the thread raised.

Wait before `os.fork()`: a lock the warm-up thread holds at the fork (this helper's, or numba's
compiler lock) stays held in the child forever (snake_planner/plan_process.py).

`kernel_input(a)` gives an array argument the layout the warm-ups compile for (float64,
C-contiguous, writeable), so a caller's read-only or strided array does not make numba
compile another specialisation (about 20 s) inside a request.
Used by snake_kinematics/compiled.py and snake_planner/compiled.py. No rclpy.
"""
from __future__ import annotations

import threading
import time
from typing import Callable

import numpy as np


def kernel_input(a) -> np.ndarray:
    """Return `a` as float64, C-contiguous and writeable (a copy only where it is not)."""
    return np.require(a, float, ['C_CONTIGUOUS', 'WRITEABLE'])


class KernelWarmUp:
    """The once-per-process warm-up of one module's kernels (see the module docstring)."""

    def __init__(self, compile_all: Callable[[], None], name: str):
        self._compile_all = compile_all
        self.name = name
        self._lock = threading.Lock()
        self._seconds: float | None = None
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None

    def run(self) -> float:
        """Compile or load every kernel on this thread (once); the seconds that took."""
        with self._lock:
            if self._seconds is None:
                t0 = time.perf_counter()
                self._compile_all()
                self._seconds = time.perf_counter() - t0
            return self._seconds

    def _run_in_background(self) -> None:
        try:
            self.run()
        except Exception as e:   # raised again by wait()
            self._error = e

    def start(self) -> None:
        """Run `run()` on a daemon thread, unless it ran or runs already."""
        with self._lock:
            if self._thread is not None or self._seconds is not None:
                return
            self._thread = threading.Thread(target=self._run_in_background, name=self.name,
                                            daemon=True)
            self._thread.start()

    def wait(self) -> float:
        """Block until the kernels are ready; the warm-up seconds (raises the thread's error)."""
        if self._thread is not None:
            self._thread.join()
        if self._error is not None:
            raise self._error
        return self.run()
