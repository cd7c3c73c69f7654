"""Start the stack's installed nodes as their own processes and wait until each is up.

Readiness is read from the ROS graph (the node's name appears), never from a fixed sleep;
the driver then waits for a subscriber on each query topic, for the recorder's matches, and
re-sends a plan request the planner refused only for lack of its inputs. Every process is
stopped with SIGINT at the end and must exit 0.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from snake_msgs_bridge.testing.isolation import NodeProcess
from snake_msgs_bridge.testing.probe import Probe


@dataclass(frozen=True)
class NodeSpec:
    package: str
    executable: str
    node_name: str
    params: dict = field(default_factory=dict)
    args: tuple = ()


class Stack:
    """The running processes; `stop()` shuts them down in reverse order."""

    def __init__(self, specs: list[NodeSpec], log_dir: Path, wrappers: dict | None = None):
        self.specs = specs
        self.log_dir = log_dir
        self.wrappers = wrappers or {}   # node name -> command prefix (its host, demo.hosts)
        self.procs: dict[str, NodeProcess] = {}

    def start(self, probe: Probe, timeout: float = 30.0, on_ready=None) -> None:
        for spec in self.specs:
            self.procs[spec.node_name] = NodeProcess(
                spec.package, spec.executable, self.log_dir / f'{spec.node_name}.log',
                params=spec.params, extra_args=list(spec.args),
                wrapper=self.wrappers.get(spec.node_name))
        pending = [s.node_name for s in self.specs]
        while pending:
            name = pending[0]
            proc = self.procs[name]
            ok = probe.spin_until(lambda: name in probe.node.get_node_names() or not proc.alive(), timeout)
            if not ok or not proc.alive():
                raise RuntimeError(f'{proc.name} did not come up (log {proc.log_path}):\n{proc.output()[-1500:]}')
            pending.pop(0)
            if on_ready:
                on_ready(name)

    def stop(self) -> dict[str, int]:
        """SIGINT every process (reverse start order); returns exit codes by node name."""
        return {name: self.procs[name].stop() for name in reversed(list(self.procs))}
