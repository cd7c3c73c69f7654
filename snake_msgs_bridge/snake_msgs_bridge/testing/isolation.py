"""
Run nodes so that parallel runs never see each other.

A private ROS_DOMAIN_ID per run (held with a lock file while the run lasts) and discovery
limited to localhost (docs/reliability.md, Network hygiene).

No rclpy here: these are environment and process helpers, used by tests and the demo.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import fcntl
import os
from pathlib import Path
import random
import shutil
import signal
import subprocess
import tempfile
import threading

from ..dds_profile import use_shipped_profile

# Domain ids 1..100 stay clear of the ephemeral port range for any participant count.
_DOMAIN_RANGE = range(1, 101)
_LOCK_DIR = Path(tempfile.gettempdir()) / 'snake-ros-domains'
# util-linux's setpriv sets the parent-death signal and execs the node (same pid)
_SETPRIV = shutil.which('setpriv')


@dataclass
class DomainLease:
    """A ROS_DOMAIN_ID no other snake run on this machine holds; release() frees it."""

    domain_id: int
    _fd: int = field(repr=False)

    def release(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def lease_domain() -> DomainLease:
    """Take a free domain id (random order; a lock file per id marks it held)."""
    _LOCK_DIR.mkdir(parents=True, exist_ok=True)
    ids = list(_DOMAIN_RANGE)
    random.shuffle(ids)
    for domain_id in ids:
        fd = os.open(_LOCK_DIR / f'{domain_id}.lock', os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            continue
        return DomainLease(domain_id, fd)
    raise RuntimeError(f'all ROS domain ids {_DOMAIN_RANGE.start}..{_DOMAIN_RANGE.stop - 1} '
                       'are in use')


def isolate_environment(domain_id: int, env: dict | None = None) -> dict:
    """
    Set the domain id, localhost-only discovery and the shipped DDS profile; return `env`.

    In `env`, default os.environ; the profile is dds_profile.use_shipped_profile's.
    """
    env = os.environ if env is None else env
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_LOCALHOST_ONLY', None)  # deprecated in Jazzy; the range above replaces it
    env.pop('ROS_STATIC_PEERS', None)
    use_shipped_profile(env)   # the stack's DDS profile unless the user chose one
    return env


def executable_path(package: str, executable: str, prefix: str | None = None) -> Path:
    """
    Where `ros2 run package executable` finds it: <prefix>/lib/<package>/<executable>.

    prefix defaults to the package's entry in AMENT_PREFIX_PATH (the colcon overlay).
    """
    if prefix is None:
        for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
            if p and (Path(p) / 'lib' / package / executable).exists():
                prefix = p
                break
        else:
            raise FileNotFoundError(f'executable {executable!r} of package {package!r} not found '
                                    'in AMENT_PREFIX_PATH')
    return Path(prefix) / 'lib' / package / executable


def ros_args(params: dict | None = None, remaps: dict | None = None,
             params_file: str | None = None) -> list[str]:
    """`--ros-args` command-line arguments for parameters, remappings and a params file."""
    args: list[str] = []
    if params_file:
        args += ['--params-file', str(params_file)]
    for k, v in (params or {}).items():
        if isinstance(v, bool):
            v = 'true' if v else 'false'
        args += ['-p', f'{k}:={v}']
    for k, v in (remaps or {}).items():
        args += ['-r', f'{k}:={v}']
    return ['--ros-args', *args] if args else []


class NodeProcess:
    """
    An installed node started as its own process; stop() sends SIGINT and waits.

    Output goes to `log_path` (a file) so a chatty node never blocks on a full pipe.
    `extra_args` are the executable's own arguments, placed before `--ros-args`; `wrapper`
    is a command that execs the rest (e.g. `ip netns exec NAME`, see netns.Host.command).
    The node is in a session of its own (a Ctrl-C at the terminal reaches only its
    starter, which stops it in order), and gets SIGTERM when the starter dies, however it
    died (setpriv --pdeathsig, where util-linux has it): a test or demo process killed by
    SIGKILL, or a subprocess.run that kills it on a KeyboardInterrupt, left its nodes
    running (a demo's seven for as long as the next suite ran). The parent-death signal
    follows the thread that started the node, so only nodes started on the main thread
    get it.
    """

    def __init__(self, package: str, executable: str, log_path: Path, params: dict | None = None,
                 remaps: dict | None = None, params_file: str | None = None,
                 env: dict | None = None, extra_args: list[str] | None = None,
                 wrapper: list[str] | None = None):
        self.name = f'{package}/{executable}'
        self.log_path = Path(log_path)
        on_main = threading.current_thread() is threading.main_thread()
        die_with_us = [_SETPRIV, '--pdeathsig', 'TERM', '--'] if _SETPRIV and on_main else []
        cmd = [*die_with_us, *(wrapper or []), str(executable_path(package, executable)),
               *(extra_args or []), *ros_args(params, remaps, params_file)]
        self._log = open(self.log_path, 'wb')
        self.proc = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT,
                                     env=dict(os.environ if env is None else env),
                                     start_new_session=True)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, wait up to `timeout` s, then SIGKILL. Returns the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self._log.close()
        return self.proc.returncode

    def kill(self) -> None:
        """SIGKILL the process group (a crash, for restart tests)."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()

    def output(self) -> str:
        """Return what the process wrote so far (also after stop(), which closes the log)."""
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors='replace')
