"""
Console-script entry of every node executable: a stop signal during the imports ends it cleanly.

An executable spends its first 0.3-1.5 s importing (rclpy, numpy, pinocchio, numba and the
kernels' cache) before `spin.spin_node` installs its stop handlers. A SIGINT in that window
(Ctrl-C, `ros2 launch` shutting down a stack that just started) raised KeyboardInterrupt
inside some import: a 30-line traceback and exit status -2. Here SIGINT and SIGTERM are
recorded from the first line on, before any heavy import (this module imports only the
standard library), and:

- a signal that came during the imports ends the process with status 0 and one line
  ("SIGINT during start-up: stopping"), no node built;
- a signal after the imports, before spin_node's own handlers, is handed to them
  (`pending_signal`), so the node stops as from any other signal.

`run(module, name)` imports `module` and calls its `main()`; the functions below are the
console_scripts of each package's setup.py (their `module` attribute names the node's own
module, which test/nodes_table.py reads). No rclpy.
"""
from __future__ import annotations

import importlib
import signal
import sys
from typing import Callable

_pending: list[int] = []


def _record(signum, frame) -> None:
    if not _pending:
        _pending.append(signum)


def pending_signal() -> int | None:
    """Return the stop signal recorded before spin_node took over (None: none came)."""
    return _pending[0] if _pending else None


def run(module: str, name: str):
    """Import `module` with SIGINT/SIGTERM recorded, then run its main() unless one came."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _record)
    main = importlib.import_module(module).main
    if _pending:
        print(f'[INFO] [{name}]: {signal.Signals(_pending[0]).name} during start-up: stopping',
              file=sys.stderr, flush=True)
        return 0
    return main()


def _entry(module: str, name: str) -> Callable[[], object]:
    def main():
        return run(module, name)

    main.__name__ = main.__qualname__ = name
    main.__doc__ = f'The {name} executable: {module}.main() (see the module docstring).'
    main.module = module
    return main


description_node = _entry('snake_description.description_node', 'description_node')
robot_node = _entry('snake_dynamics.robot_node', 'robot_node')
torque_node = _entry('snake_dynamics.torque_node', 'torque_node')
ik_node = _entry('snake_kinematics.ik_node', 'ik_node')
recorder = _entry('snake_msgs_bridge.recorder', 'recorder')
replayer = _entry('snake_msgs_bridge.replayer', 'replayer')
obstacle_node = _entry('snake_planner.obstacle_node', 'obstacle_node')
planner_node = _entry('snake_planner.planner_node', 'planner_node')
teleop_node = _entry('snake_planner.teleop_node', 'teleop_node')
viewer = _entry('snake_viewer.viewer_node', 'viewer')
