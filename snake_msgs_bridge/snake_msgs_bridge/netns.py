"""
Several hosts on one machine: network namespaces on one bridge, with faults on the wire.

Each host (by default `robot`, `compute`, `operator`) is a network namespace with its own
address on a private /24, joined through a veth pair to a bridge that lives in a fourth
namespace of its own (the switch), so nothing of the machine's own network is touched and
traffic only ever flows on loopback and on these links. Needs root (`ip`, `tc`, `nft`).

Every name is unique to one run: namespaces are called `snakehosts-<run>-<role>`, and a
run holds the lock file /tmp/snake-netns/<run>.lock (flock) while it lasts. `HostNetwork.up()`
first removes the namespaces of every run whose lock nobody holds (a killed run's
leftovers); `down()` (also called at interpreter exit and by the context manager) stops what
still runs inside our namespaces and deletes them.

Faults, with what a kernel without netem has:
- random loss: an nftables rule `numgen random mod 100 < P drop` on each host's link, for
  the UDP ports of one DDS domain, on egress (so each way of every host pair loses P %);
- a bandwidth squeeze: `tc ... tbf` on both ends of a host's link;
- a cut: the switch's port of a host set down (the host sees its carrier go).

No rclpy here; `python -m snake_msgs_bridge.netns` holds a network open for manual use.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
from dataclasses import dataclass
import fcntl
import json
import os
from pathlib import Path
import re
import secrets
import shutil
import signal
import subprocess
import time

PREFIX = 'snakehosts'
LOCK_DIR = Path('/tmp/snake-netns')
ROLES = ('robot', 'compute', 'operator')
SUBNET = '10.216.0'  # hosts get .1, .2, ... on this private /24 inside our namespaces
HOST_IFACE = 'eth0'  # the host's end of its veth pair (inside the host namespace)
BRIDGE = 'br0'  # in the switch namespace
NFT_TABLE = 'snake_faults'
# Fast DDS 2.14+ built-in transports: UDPv4 only, socket send/receive buffers of 4 MB (the
# kernel caps them at net.core.rmem_max / wmem_max).
UDP_SOCKETS = 'UDPv4?sockets_size=4MB'
# Where each node of the stack runs (issue 16): the driver on the robot's computer, planning
# on a workstation, recording and the operator's client on a laptop.
PLACEMENT = {
    'description_node': 'robot',
    'robot_node': 'robot',
    'ik_node': 'compute',
    'torque_node': 'compute',
    'obstacle_node': 'compute',
    'planner_node': 'compute',
    'recorder': 'operator',
    'client': 'operator',
}
_NAME = re.compile(rf'^{PREFIX}-([0-9a-f]+)-([a-z]+)$')


class NetnsError(RuntimeError):
    """
    The network namespaces cannot be made or changed.

    The namespaces cannot be made or changed (not root, no `ip`/`nft`, a kernel without network
    namespaces); the message says which command failed and its output.
    """


def dds_port_range(domain_id: int) -> tuple[int, int]:
    """Return the UDP ports of RTPS domain `domain_id` (PB 7400, DG 250): first and last."""
    base = 7400 + 250 * int(domain_id)
    return base, base + 249


def _run(*cmd: str, stdin: str | None = None, check: bool = True) -> str:
    try:
        done = subprocess.run(cmd, input=stdin, capture_output=True, text=True, timeout=30)
    except FileNotFoundError as e:
        raise NetnsError(
            f'{cmd[0]} not found ({e}); `./snake setup` installs nftables and '
            f'iptables, iproute2 provides ip and tc'
        ) from None
    if check and done.returncode != 0:
        raise NetnsError(f'`{" ".join(cmd)}` failed ({done.returncode}): {done.stderr.strip()}')
    return done.stdout


def namespaces() -> list[str]:
    """Every network namespace name on the machine (`ip netns list`)."""
    return [line.split()[0] for line in _run('ip', 'netns', 'list').splitlines() if line.strip()]


def _kill_inside(ns: str) -> None:
    """SIGKILL what still runs in one of our namespaces (processes we started there)."""
    for pid in _run('ip', 'netns', 'pids', ns, check=False).split():
        with contextlib.suppress(ProcessLookupError, ValueError):
            os.kill(int(pid), signal.SIGKILL)


def _delete(ns: str) -> None:
    _kill_inside(ns)
    _run('ip', 'netns', 'delete', ns, check=False)


def remove_stale() -> list[str]:
    """Delete the namespaces of runs that no longer hold their lock; returns their names."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    removed = []
    by_run: dict[str, list[str]] = {}
    for ns in namespaces():
        if m := _NAME.match(ns):
            by_run.setdefault(m.group(1), []).append(ns)
    for run, names in by_run.items():
        lock = LOCK_DIR / f'{run}.lock'
        fd = os.open(lock, os.O_CREAT | os.O_RDWR, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            continue  # a live run
        finally:
            os.close(fd)
        for ns in names:
            _delete(ns)
            removed.append(ns)
        lock.unlink(missing_ok=True)
    return removed


@dataclass(frozen=True)
class Host:
    """One host: its role, namespace, address, and the switch port it hangs on."""

    role: str
    netns: str
    address: str
    port: str  # interface name in the switch namespace

    def command(self, argv: list[str]) -> list[str]:
        """`argv` run on this host (`ip netns exec`, which execs it: the pid is argv's)."""
        return ['ip', 'netns', 'exec', self.netns, *argv]


class HostNetwork:
    """
    The hosts of one run.

    Use as a context manager, or up() ... down().
    """

    def __init__(self, roles: tuple[str, ...] = ROLES, run: str | None = None):
        if len(set(roles)) != len(roles) or not all(re.fullmatch('[a-z]+', r) for r in roles):
            raise ValueError(f'roles must be distinct lower-case words, got {roles}')
        self.run = secrets.token_hex(3) if run is None else run
        self.switch = f'{PREFIX}-{self.run}-switch'
        self.hosts = {
            role: Host(role, f'{PREFIX}-{self.run}-{role}', f'{SUBNET}.{k + 1}', f'p{k}')
            for k, role in enumerate(roles)
        }
        self._lock_fd = -1
        self._made: list[str] = []

    @classmethod
    def attach(cls, spec: str) -> 'HostNetwork':
        """
        Return the network another process made, from its `spec` ('<run>:<role>,<role>,...').

        Its faults can be set from here; down() leaves it alone (its maker owns it).
        """
        run, roles = spec.split(':')
        return cls(tuple(roles.split(',')), run)

    @property
    def spec(self) -> str:
        """Return what attach() takes to reach this network from another process."""
        return f'{self.run}:{",".join(self.hosts)}'

    def __getitem__(self, role: str) -> Host:
        return self.hosts[role]

    def __enter__(self) -> 'HostNetwork':
        return self.up()

    def __exit__(self, *exc) -> None:
        self.down()

    @property
    def addresses(self) -> list[str]:
        return [h.address for h in self.hosts.values()]

    # --- life cycle ----------------------------------------------------------------------

    def up(self) -> 'HostNetwork':
        """Remove stale runs' namespaces, then make the switch and every host."""
        if os.geteuid() != 0:
            raise NetnsError('network namespaces need root (ip netns add); run as root')
        for tool in ('ip', 'tc', 'nft'):
            if shutil.which(tool) is None:
                raise NetnsError(
                    f'{tool} not found; `./snake setup` installs nftables and iptables'
                )
        remove_stale()
        LOCK_DIR.mkdir(parents=True, exist_ok=True)
        self._lock_fd = os.open(LOCK_DIR / f'{self.run}.lock', os.O_CREAT | os.O_RDWR, 0o600)
        fcntl.flock(self._lock_fd, fcntl.LOCK_EX)
        atexit.register(self.down)
        try:
            self._add_ns(self.switch)
            sw = ('ip', '-n', self.switch)
            _run(*sw, 'link', 'add', BRIDGE, 'type', 'bridge', 'mcast_snooping', '0')
            _run(*sw, 'link', 'set', BRIDGE, 'up')
            for host in self.hosts.values():
                self._add_ns(host.netns)
                _run(
                    *sw,
                    'link',
                    'add',
                    host.port,
                    'type',
                    'veth',
                    'peer',
                    'name',
                    HOST_IFACE,
                    'netns',
                    host.netns,
                )
                _run(*sw, 'link', 'set', host.port, 'master', BRIDGE, 'up')
                hn = ('ip', '-n', host.netns)
                _run(*hn, 'addr', 'add', f'{host.address}/24', 'dev', HOST_IFACE)
                _run(*hn, 'link', 'set', HOST_IFACE, 'up')
                # DDS discovery multicasts to 239.255.0.1: without a route it cannot leave.
                _run(*hn, 'route', 'add', '224.0.0.0/4', 'dev', HOST_IFACE)
        except BaseException:
            self.down()
            raise
        return self

    def _add_ns(self, name: str) -> None:
        _run('ip', 'netns', 'add', name)
        self._made.append(name)
        _run('ip', '-n', name, 'link', 'set', 'lo', 'up')
        # IPv4 only: no IPv6 link-local chatter on the links (DDS here is UDPv4).
        _run(
            'ip',
            'netns',
            'exec',
            name,
            'sysctl',
            '-q',
            '-w',
            'net.ipv6.conf.all.disable_ipv6=1',
            check=False,
        )

    def down(self) -> None:
        """
        Stop what runs inside our namespaces, delete them, free the lock.

        Idempotent.
        """
        for ns in reversed(self._made):
            _delete(ns)
        self._made = []
        if self._lock_fd >= 0:
            (LOCK_DIR / f'{self.run}.lock').unlink(missing_ok=True)
            os.close(self._lock_fd)
            self._lock_fd = -1
        atexit.unregister(self.down)

    # --- environment ---------------------------------------------------------------------

    def ros_env(self, base: dict | None = None, static_peers: bool = False) -> dict:
        """
        Environment for nodes on these hosts.

        SUBNET discovery (ROS_STATIC_PEERS = every host's address when `static_peers`), UDPv4 only
        (namespaces share /dev/shm, so Fast DDS's shared-memory transport would carry data past the
        links) with 4 MB socket buffers (UDP_SOCKETS): with the kernel's default 208 KiB a receiver
        descheduled for a moment overflows at a few thousand messages per second, and a KEEP_LAST
        writer overwrites the lost samples before it can repair them.
        """
        env = dict(os.environ if base is None else base)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET'
        env.pop('ROS_LOCALHOST_ONLY', None)
        if static_peers:
            env['ROS_STATIC_PEERS'] = ';'.join(self.addresses)
        else:
            env.pop('ROS_STATIC_PEERS', None)
        env['FASTDDS_BUILTIN_TRANSPORTS'] = UDP_SOCKETS
        return env

    @contextlib.contextmanager
    def inside(self, role: str):
        """
        Run the calling thread in a host's namespace for the block.

        Run the calling thread in a host's namespace for the block (sockets and threads made
        meanwhile, e.g. by rclpy.init and a Node, stay there); then return.
        """
        back = os.open('/proc/thread-self/ns/net', os.O_RDONLY)
        there = os.open(f'/run/netns/{self.hosts[role].netns}', os.O_RDONLY)
        try:
            os.setns(there, os.CLONE_NEWNET)
            yield self.hosts[role]
        finally:
            os.setns(back, os.CLONE_NEWNET)
            os.close(there)
            os.close(back)

    # --- observation ---------------------------------------------------------------------

    def counters(self, role: str) -> dict[str, int]:
        """Counters of a host's link: rx_bytes, tx_bytes, rx_packets, tx_packets."""
        info = json.loads(
            _run('ip', '-n', self.hosts[role].netns, '-j', '-s', 'link', 'show', HOST_IFACE)
        )[0]
        stats = info['stats64']
        return {
            'rx_bytes': stats['rx']['bytes'],
            'tx_bytes': stats['tx']['bytes'],
            'rx_packets': stats['rx']['packets'],
            'tx_packets': stats['tx']['packets'],
        }

    def dropped(self) -> dict[str, int]:
        """Packets our rules (loss, multicast) dropped so far, per host (0 without rules)."""
        out = {}
        for role, host in self.hosts.items():
            text = _run(
                'ip',
                'netns',
                'exec',
                host.netns,
                'nft',
                '-j',
                'list',
                'table',
                'inet',
                NFT_TABLE,
                check=False,
            )
            count = 0
            if text.strip():
                for item in json.loads(text).get('nftables', []):
                    for expr in item.get('rule', {}).get('expr', []):
                        if 'counter' in expr:
                            count += int(expr['counter']['packets'])
            out[role] = count
        return out

    # --- faults --------------------------------------------------------------------------

    def set_loss(
        self,
        percent: int,
        domain_id: int,
        roles: tuple[str, ...] | None = None,
        drop_multicast: bool = False,
    ) -> None:
        """
        Drop a share of a DDS domain's UDP packets on every host's link.

        Drop `percent` % of the UDP packets of DDS domain `domain_id` leaving each host's link
        (nftables numgen), counted; `drop_multicast` also drops every multicast packet (a network
        without multicast). Replaces any earlier rule of ours on those hosts.
        """
        if not 0 <= percent <= 100:
            raise ValueError(f'percent must be in 0..100, got {percent}')
        lo, hi = dds_port_range(domain_id)
        rules = [
            f'oifname "{HOST_IFACE}" udp dport {lo}-{hi} '
            f'numgen random mod 100 < {int(percent)} counter drop'
        ]
        if drop_multicast:
            rules.insert(0, f'oifname "{HOST_IFACE}" ip daddr 224.0.0.0/4 counter drop')
            rules.insert(0, f'iifname "{HOST_IFACE}" ip daddr 224.0.0.0/4 counter drop')
        for role in roles or tuple(self.hosts):
            self._nft(role, rules)

    def clear_loss(self) -> None:
        for role in self.hosts:
            self._nft(role, [])

    def _nft(self, role: str, rules: list[str]) -> None:
        """
        Replace our nftables table on a host with `rules`.

        Replace our table on a host with `rules` (those naming iifname filter its input, the others
        its output).
        """
        ns = self.hosts[role].netns
        _run('ip', 'netns', 'exec', ns, 'nft', 'delete', 'table', 'inet', NFT_TABLE, check=False)
        if not rules:
            return
        chains = {
            'out': [r for r in rules if not r.startswith('iifname')],
            'in': [r for r in rules if r.startswith('iifname')],
        }
        script = f'table inet {NFT_TABLE} {{\n'
        for chain, hook in (('out', 'output'), ('in', 'input')):
            script += (
                f'  chain {chain} {{\n    type filter hook {hook} priority 0; policy accept;\n'
                + ''.join(f'    {r}\n' for r in chains[chain])
                + '  }\n'
            )
        _run('ip', 'netns', 'exec', ns, 'nft', '-f', '-', stdin=script + '}\n')

    def limit_rate(
        self, role: str, rate: str = '1mbit', burst: str = '16kb', latency: str = '100ms'
    ) -> None:
        """
        Put a token bucket (tc tbf) of `rate` on both ends of a host's link.

        What the host sends and what it receives each squeeze through `rate`; excess waits up to
        `latency` in the queue, then is dropped.
        """
        host = self.hosts[role]
        for ns, dev in ((host.netns, HOST_IFACE), (self.switch, host.port)):
            _run(
                'ip',
                'netns',
                'exec',
                ns,
                'tc',
                'qdisc',
                'replace',
                'dev',
                dev,
                'root',
                'tbf',
                'rate',
                rate,
                'burst',
                burst,
                'latency',
                latency,
            )

    def clear_rate(self, role: str) -> None:
        host = self.hosts[role]
        for ns, dev in ((host.netns, HOST_IFACE), (self.switch, host.port)):
            _run('ip', 'netns', 'exec', ns, 'tc', 'qdisc', 'del', 'dev', dev, 'root', check=False)

    def cut(self, role: str) -> None:
        """Pull a host's cable: its switch port goes down (its link loses carrier)."""
        _run('ip', '-n', self.switch, 'link', 'set', self.hosts[role].port, 'down')

    def restore(self, role: str) -> None:
        _run('ip', '-n', self.switch, 'link', 'set', self.hosts[role].port, 'up')


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog='python -m snake_msgs_bridge.netns',
        description='Make the robot/compute/operator hosts and hold them until Ctrl-C.',
    )
    p.add_argument('--cleanup', action='store_true', help="only remove stale runs' namespaces")
    args = p.parse_args(argv)
    if args.cleanup:
        print('\n'.join(remove_stale()) or 'nothing stale')
        return 0
    with HostNetwork() as net:
        for host in net.hosts.values():
            print(f'{host.role:>9}: {host.address}  ip netns exec {host.netns} <command>')
        print('Ctrl-C removes them.')
        with contextlib.suppress(KeyboardInterrupt):
            while True:
                time.sleep(3600)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
