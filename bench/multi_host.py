"""Across hosts: the stack's DDS traffic between network namespaces (snake_msgs_bridge.netns),
over clean and lossy links. Prints tables; never asserts.

1. IK round trip (one request at a time, test/multi_host_client.py ik-rtt on `operator`,
   ik_node on `compute`): loopback (both on one host), across hosts on a clean link, and
   with 5 % random loss each way (nftables numgen on the DDS ports) with Fast DDS's
   default settings against the shipped profile (snake_msgs_bridge/config/fastdds_profile.xml).
2. The recorder's lossless rate across hosts: /joint_states published at 5000 msg/s on
   `robot`, the recorder on `operator`; lost = sent - in file, on a clean link and at 5 %
   loss, with the stack's writer depth (100) and 1000; loopback (both on one host) beside it.
3. A bandwidth squeeze: robot_node's /joint_states at 100 Hz (plus description_node's
   topics, the recorder) while the robot's link goes through a 1 Mbit/s token bucket (tc
   tbf): per QoS (reliable, the stack's; best effort) what is lost and what is late.

All hosts use UDPv4 only (namespaces share /dev/shm) and the session's private domain.

    ./snake bench multi_host [--requests 200] [--seconds 2] [--phase 3]
                             [--only ik recorder squeeze]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from snake_msgs_bridge import topics
from snake_msgs_bridge.dds_profile import PROFILE_VARS
from snake_msgs_bridge.netns import HostNetwork
from snake_msgs_bridge.recording import read_messages
from snake_msgs_bridge.testing.isolation import NodeProcess, isolate_environment, lease_domain
from snake_msgs_bridge.testing.machine import describe

ROOT = Path(__file__).resolve().parent.parent
CLIENT = ROOT / 'test' / 'multi_host_client.py'
LOSS = 5


def client(net: HostNetwork, role: str, env: dict, scenario: str, out: Path, *args: str) -> dict:
    cmd = net[role].command([sys.executable, str(CLIENT), scenario, '--out', str(out), *args])
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=3600)
    result = json.loads(out.read_text()) if out.is_file() else {'error': done.stderr[-2000:]}
    if 'error' in result:
        raise RuntimeError(f'{scenario} on {role}: {result["error"]}')
    return result


EMPTY_PROFILES = (
    '<?xml version="1.0" encoding="UTF-8" ?>\n'
    '<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"/>\n'
)


def default_dds(env: dict, tmp: Path) -> dict:
    """The same environment with Fast DDS's built-in settings: a profiles file that sets
    nothing (an empty variable works too, but Fast DDS logs an XMLPARSER error for it)."""
    path = tmp / 'empty_profiles.xml'
    path.write_text(EMPTY_PROFILES)
    return {**env, **{var: str(path) for var in PROFILE_VARS}}


def ik_case(
    net: HostNetwork,
    env: dict,
    client_role: str,
    loss: int,
    domain: int,
    requests: int,
    tmp: Path,
    label: str,
) -> np.ndarray:
    """Round trips (ms) of one configuration; a fresh ik_node and client each time."""
    net.set_loss(loss, domain) if loss else net.clear_loss()
    ik = NodeProcess(
        'snake_kinematics',
        'ik_node',
        tmp / f'ik-{label}.log',
        env=env,
        wrapper=net['compute'].command([]),
    )
    try:
        result = client(
            net, client_role, env, 'ik-rtt', tmp / f'ik-{label}.json', '--requests', str(requests)
        )
    finally:
        ik.stop()
        net.clear_loss()
    rtt = np.array([np.nan if r is None else r for r in result['rtt_s']]) * 1e3
    if result['ok'] != requests:
        print(
            f'  {label}: {requests - result["ok"]} of {requests} not answered OK', file=sys.stderr
        )
    return rtt


def bench_ik(net: HostNetwork, env: dict, domain: int, requests: int, tmp: Path) -> None:
    cases = [
        ('loopback (one host), shipped profile', 'compute', 0, env),
        ('across hosts, clean, Fast DDS defaults', 'operator', 0, default_dds(env, tmp)),
        ('across hosts, clean, shipped profile', 'operator', 0, env),
        (
            f'across hosts, {LOSS} % loss each way, Fast DDS defaults',
            'operator',
            LOSS,
            default_dds(env, tmp),
        ),
        (f'across hosts, {LOSS} % loss each way, shipped profile', 'operator', LOSS, env),
    ]
    print(f'1. IK round trip, {requests} requests one at a time (ms)')
    print(f'{"":>48} {"median":>8} {"p99":>8} {"max":>8} {"answered":>9}')
    for k, (label, role, loss, e) in enumerate(cases):
        rtt = ik_case(net, e, role, loss, domain, requests, tmp, str(k))
        ok = np.isfinite(rtt)
        print(
            f'{label:>48} {np.median(rtt[ok]):>8.2f} {np.percentile(rtt[ok], 99):>8.2f} '
            f'{rtt[ok].max():>8.1f} {int(ok.sum()):>5}/{requests}',
            flush=True,
        )


def recorder_case(
    net: HostNetwork,
    env: dict,
    pub_role: str,
    loss: int,
    domain: int,
    rate: float,
    count: int,
    depth: int,
    tmp: Path,
    label: str,
) -> tuple[float, int]:
    net.set_loss(loss, domain) if loss else net.clear_loss()
    path = tmp / f'rec-{label}.mcap'
    rec = NodeProcess(
        'snake_msgs_bridge',
        'recorder',
        tmp / f'rec-{label}.log',
        env=env,
        params={'output': str(path), 'topics': f"['{topics.JOINT_STATES.name}']"},
        wrapper=net['operator'].command([]),
    )
    try:
        result = client(
            net,
            pub_role,
            env,
            'publish',
            tmp / f'pub-{label}.json',
            '--count',
            str(count),
            '--pub-rate',
            str(rate),
            '--depth',
            str(depth),
        )
    finally:
        rec.stop()
        net.clear_loss()
    got = len({m.data for m in read_messages(path)})
    return result['achieved'], count - got


def bench_recorder(net: HostNetwork, env: dict, domain: int, seconds: float, tmp: Path) -> None:
    rate = 5000.0
    count = int(rate * seconds)
    print(
        f'2. recorder on operator, /joint_states at {rate:.0f} msg/s for {seconds:g} s '
        f'({count} messages)'
    )
    print(f'{"publisher":>34} {"writer depth":>12} {"achieved msg/s":>14} {"lost":>6}')
    for depth in (topics.JOINT_STATES.qos.depth, 1000):
        for k, (label, role, loss) in enumerate(
            [
                ('loopback (same host)', 'operator', 0),
                ('robot host, clean link', 'robot', 0),
                (f'robot host, {LOSS} % loss each way', 'robot', LOSS),
            ]
        ):
            achieved, lost = recorder_case(
                net, env, role, loss, domain, rate, count, depth, tmp, f'{depth}-{k}'
            )
            print(f'{label:>34} {depth:>12} {achieved:>14.0f} {lost:>6}', flush=True)


def bench_squeeze(net: HostNetwork, env: dict, phase: float, tmp: Path) -> None:
    procs = [
        NodeProcess(
            'snake_dynamics',
            'robot_node',
            tmp / 'sq-robot.log',
            env=env,
            wrapper=net['robot'].command([]),
        ),
        NodeProcess(
            'snake_description',
            'description_node',
            tmp / 'sq-description.log',
            env=env,
            wrapper=net['robot'].command([]),
        ),
        NodeProcess(
            'snake_msgs_bridge',
            'recorder',
            tmp / 'sq-recorder.log',
            env=env,
            params={'output': str(tmp / 'squeeze.mcap')},
            wrapper=net['operator'].command([]),
        ),
    ]
    try:
        result = client(
            net,
            'operator',
            env,
            'squeeze',
            tmp / 'squeeze.json',
            '--net',
            net.spec,
            '--phase',
            str(phase),
            '--rate',
            '1mbit',
        )
    finally:
        for p in reversed(procs):
            p.stop()
    ph = result['phases']
    bounds = [
        ('clean', ph['clean_start'], ph['squeezed_start']),
        ('squeezed to 1 Mbit/s', ph['squeezed_start'], ph['after_start']),
        ('after the squeeze', ph['after_start'], ph['end']),
    ]
    recorded = [
        (
            m.log_time_ns,
            int.from_bytes(m.data[4:8], 'little') * 1_000_000_000
            + int.from_bytes(m.data[8:12], 'little'),
        )
        for m in read_messages(tmp / 'squeeze.mcap')
        if m.topic == topics.JOINT_STATES.resolved()
    ]
    seen = {**result['seen'], 'reliable (recorder)': recorded}
    grid = sorted({s for box in seen.values() for _, s in box})
    period = int(np.median(np.diff(grid)))
    print(
        f'3. /joint_states at 100 Hz from robot to operator, robot link through tc tbf 1 Mbit/s '
        f'in the middle phase ({phase:g} s, {2 * phase:g} s, {phase:g} s); '
        f'late: delivered > 100 ms after its stamp; '
        f'lost: never delivered (stamps from the grid t0 + k * {period / 1e6:g} ms)'
    )
    print(
        f'{"phase":>22} {"reader":>22} {"sent":>6} {"lost":>6} {"late":>6} {"latency p50 ms":>15} '
        f'{"p99 ms":>8} {"max ms":>8}'
    )
    for name, lo, hi in bounds:
        sent = [s for s in range(grid[0], grid[-1] + 1, period) if lo <= s < hi]
        for reader, box in seen.items():
            got = {s: t for t, s in box}
            lat = np.array([(got[s] - s) / 1e6 for s in sent if s in got])
            lost = sum(s not in got for s in sent)
            late = int((lat > 100).sum())
            p50, p99, mx = (
                (np.median(lat), np.percentile(lat, 99), lat.max()) if lat.size else (np.nan,) * 3
            )
            print(
                f'{name:>22} {reader:>22} {len(sent):>6} {lost:>6} {late:>6} {p50:>15.1f} '
                f'{p99:>8.1f} '
                f'{mx:>8.1f}',
                flush=True,
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--requests', type=int, default=200, help='IK requests per case')
    parser.add_argument('--seconds', type=float, default=2.0, help='recorder: publishing time (s)')
    parser.add_argument('--phase', type=float, default=3.0, help='squeeze: length of a phase (s)')
    parser.add_argument(
        '--only',
        nargs='+',
        choices=('ik', 'recorder', 'squeeze'),
        default=['ik', 'recorder', 'squeeze'],
    )
    args = parser.parse_args()
    lease = lease_domain()
    isolate_environment(lease.domain_id)
    print(f'machine: {describe()}')
    try:
        with HostNetwork() as net, tempfile.TemporaryDirectory() as tmp:
            env = net.ros_env()
            print(
                f'hosts: {", ".join(f"{h.role} {h.address}" for h in net.hosts.values())}; '
                f'ROS_DOMAIN_ID={lease.domain_id}, SUBNET discovery, UDPv4; shipped profile '
                f'{env["FASTRTPS_DEFAULT_PROFILES_FILE"]}'
            )
            if 'ik' in args.only:
                bench_ik(net, env, lease.domain_id, args.requests, Path(tmp))
            if 'recorder' in args.only:
                bench_recorder(net, env, lease.domain_id, args.seconds, Path(tmp))
            if 'squeeze' in args.only:
                bench_squeeze(net, env, args.phase, Path(tmp))
    finally:
        lease.release()


if __name__ == '__main__':
    main()
