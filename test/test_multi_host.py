"""The stack on three hosts: network namespaces robot / compute / operator on one bridge
(snake_msgs_bridge.netns), real DDS over UDP between them, faults on the wire.

Placement (netns.PLACEMENT): description_node and robot_node on `robot`; ik_node,
torque_node, obstacle_node and planner_node on `compute`; the recorder and the operator's
client (test/multi_host_client.py, its own process) on `operator`. Discovery: SUBNET
(multicast), and ROS_STATIC_PEERS with every multicast packet dropped. The session's private
domain id (conftest) and the shipped DDS profile apply, UDPv4 only.

Checked apart from the code under test: IK answers by pinocchio FK (safety_oracle), the
recording read with rosbags, commands and states by the safety oracle, /joint_states
completeness by robot_node's fixed stamp grid, and that the traffic crossed the links by
the interfaces' own byte counters. Needs root; if the namespaces cannot be made the tests
fail, saying why.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from snake_description import default_model
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import OK
from snake_msgs_bridge.netns import (PLACEMENT, PREFIX, HostNetwork, NetnsError, namespaces,
                                     remove_stale)
from snake_msgs_bridge.testing.isolation import NodeProcess

from testkit.safety_oracle import SafetyChecker, solids_from_markers

pytestmark = pytest.mark.system
ROOT = Path(__file__).resolve().parent.parent
CLIENT = ROOT / 'test' / 'multi_host_client.py'
MODEL = default_model()
LOSS_PERCENT = 5
CUT_S = 2.0
STACK = [
    ('snake_description', 'description_node', {}),
    ('snake_dynamics', 'robot_node', {}),
    ('snake_kinematics', 'ik_node', {}),
    ('snake_dynamics', 'torque_node', {}),
    ('snake_planner', 'obstacle_node', {'scene': 'default'}),
    ('snake_planner', 'planner_node', {'profile': 'stop_at_via_points'}),
]


def make_network() -> HostNetwork:
    try:
        return HostNetwork().up()
    except (NetnsError, OSError) as e:
        pytest.fail(
            f'the multi-host tests need network namespaces (root, iproute2, nftables; '
            f'`./snake setup` installs nftables): {e}',
            pytrace=False,
        )


class Hosts:
    """Node processes on the hosts of one network; stop() asserts clean exits."""

    def __init__(self, net: HostNetwork, log_dir: Path, static_peers: bool = False):
        self.net, self.log_dir = net, log_dir
        self.env = net.ros_env(static_peers=static_peers)
        self.procs: list[NodeProcess] = []

    def start(
        self, package: str, executable: str, params: dict | None = None, role: str | None = None
    ):
        role = role or PLACEMENT[executable]
        proc = NodeProcess(
            package,
            executable,
            self.log_dir / f'{role}-{executable}-{len(self.procs)}.log',
            params=params,
            env=self.env,
            wrapper=self.net[role].command([]),
        )
        self.procs.append(proc)
        return proc

    def client(self, scenario: str, out: Path, *args: str, timeout: float = 120.0) -> dict:
        cmd = self.net['operator'].command(
            [sys.executable, str(CLIENT), scenario, '--out', str(out), *args]
        )
        done = subprocess.run(cmd, env=self.env, capture_output=True, text=True, timeout=timeout)
        result = json.loads(out.read_text()) if out.is_file() else {}
        assert done.returncode == 0 and 'error' not in result, (
            f'client {scenario} failed ({done.returncode}): {result.get("error")}\n'
            f'{done.stderr[-3000:]}\n'
            + self.logs()
        )
        return result

    def logs(self) -> str:
        return '\n'.join(f'--- {p.name} ---\n{p.output()[-1500:]}' for p in self.procs)

    def stop(self, proc: NodeProcess | None = None) -> None:
        targets = [proc] if proc is not None else list(reversed(self.procs))
        failures = []
        for p in targets:
            alive = p.alive()
            code = p.stop()
            if alive and code != 0:
                failures.append(f'{p.name} exited {code}:\n{p.output()[-2000:]}')
            if p in self.procs and proc is not None:
                self.procs.remove(p)
        assert not failures, '\n'.join(failures)


@pytest.fixture(scope='module')
def net():
    n = make_network()
    yield n
    n.down()


@pytest.fixture(scope='module')
def stack(net, tmp_path_factory):
    hosts = Hosts(net, tmp_path_factory.mktemp('hosts'))
    for package, executable, params in STACK:
        hosts.start(package, executable, params)
    yield hosts
    hosts.stop()


def read_bag(path: Path) -> dict[str, list]:
    """topic -> [(message, raw CDR length)] by rosbags (not our reader)."""
    out: dict[str, list] = {}
    with AnyReader([path]) as reader:
        for connection, _, raw in reader.messages():
            out.setdefault(connection.topic, []).append(
                (reader.deserialize(raw, connection.msgtype), len(raw))
            )
    return out


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def joint_arrays(msgs) -> tuple[np.ndarray, np.ndarray]:
    """Times (s) and positions in model joint order of JointState messages, by stamp."""
    msgs = sorted(msgs, key=stamp_ns)
    order = [list(msgs[0].name).index(n) for n in MODEL.joint_names]
    t = np.array([stamp_ns(m) for m in msgs], dtype=np.int64)
    return (t - t[0]) * 1e-9, np.array([np.asarray(m.position)[order] for m in msgs])


def with_recorder(
    hosts: Hosts, bag: Path, scenario: str, out: Path, *args: str
) -> tuple[dict, dict]:
    rec = hosts.start('snake_msgs_bridge', 'recorder', {'output': str(bag)})
    try:
        result = hosts.client(scenario, out, *args)
    finally:
        hosts.stop(rec)
    return result, read_bag(bag)


def test_three_hosts_plan_ik_torque_with_random_loss_each_way(net, stack, tmp_path, ros_domain_id):
    before = {role: net.counters(role) for role in net.hosts}
    net.set_loss(LOSS_PERCENT, ros_domain_id)
    try:
        result, bag = with_recorder(
            stack, tmp_path / 'bag', 'system', tmp_path / 'system.json', '--requests', '100'
        )
        dropped = net.dropped()
    finally:
        net.clear_loss()
    after = {role: net.counters(role) for role in net.hosts}
    assert (
        sum(dropped.values()) > 20
    ), f'the loss rule dropped too little to mean anything: {dropped}'

    # every IK query answered, exactly (pinocchio FK of the answer is the target)
    checker = SafetyChecker(MODEL)
    answers = result['ik']
    assert len(answers) == 100
    assert all(a['level'] == OK and a['position'] is not None for a in answers), [
        a for a in answers if a['level'] != OK or a['position'] is None
    ][:3]
    tips = checker.frame_origins(np.array([a['position'] for a in answers]))[:, -1]
    assert np.abs(tips - np.array([a['target'] for a in answers])).max() < 1e-9
    rtt = np.array([a['rtt_s'] for a in answers]) * 1e3
    print(
        f'\nIK round trip across hosts, {LOSS_PERCENT} % loss each way: '
        f'median {np.median(rtt):.1f} ms, '
        f'p99 {np.percentile(rtt, 99):.1f} ms, max {rtt.max():.1f} ms; dropped {dropped}'
    )
    # Fast DDS's default heartbeat (3 s) would stall a lost query for seconds
    assert rtt.max() < 1000.0, f'a query stalled: max round trip {rtt.max():.0f} ms'
    assert result['plan_values']['reason'] == 'ok' and result['plan_points'] > 10
    assert (
        result['torque_values']['reason'] == 'ok'
        and result['torque_points'] == result['plan_points']
    )

    # every message is in the recording (operator host): each query's answers once, and
    # robot_node's /joint_states without a hole in its fixed 10 ms stamp grid
    for name in (topics.IK_SOLUTION.name, topics.IK_STATUS.name):
        stamps = [stamp_ns(m) for m, _ in bag[topics.topic_of(name).resolved()]]
        assert sorted(s for s in stamps if s >= 1_000_000) == [a['stamp'] for a in answers], name
    assert result['plan_stamp'] in [stamp_ns(m) for m, _ in bag[topics.PLAN_TRAJECTORY.resolved()]]
    assert 3_000_000 in [stamp_ns(m) for m, _ in bag[topics.DYNAMICS_TORQUES.resolved()]]
    js = np.array(sorted(stamp_ns(m) for m, _ in bag[topics.JOINT_STATES.resolved()]), dtype=np.int64)
    steps = np.diff(js)
    assert (
        len(js) > 100 and np.abs(steps - 10_000_000).max() <= 1000
    ), f'/joint_states missing in the recording: gaps {np.unique(steps[steps > 10_001_000])[:5]}'
    # what the planner streamed stays inside every limit and clear of the obstacles
    t, Q = joint_arrays([m for m, _ in bag[topics.JOINT_COMMAND.resolved()]])
    obstacles = solids_from_markers(bag[topics.OBSTACLES.resolved()][-1][0])
    report = checker.check(t, Q, obstacles)
    assert report.ok, report.violations[:5]

    # the traffic crossed the links: the robot host sent at least every byte of robot-side
    # messages the operator's recorder holds, the operator received them
    robot_bytes = sum(
        n
        for name in (topics.JOINT_STATES.name, topics.TIP.name, topics.LINK_POSES.name)
        for _, n in bag.get(name, [])
    )
    sent = after['robot']['tx_bytes'] - before['robot']['tx_bytes']
    received = after['operator']['rx_bytes'] - before['operator']['rx_bytes']
    assert sent >= robot_bytes and received >= robot_bytes, (sent, received, robot_bytes)
    assert after['compute']['tx_bytes'] > before['compute']['tx_bytes']


def test_link_to_robot_cut_mid_motion_stops_safely_and_recovers(net, stack, tmp_path):
    result, bag = with_recorder(
        stack,
        tmp_path / 'bag',
        'linkcut',
        tmp_path / 'linkcut.json',
        '--net',
        net.spec,
        '--cut',
        str(CUT_S),
    )
    mono, wall = result['clock']

    def wall_ns(t_mono: float) -> int:
        return wall + int((t_mono - mono) * 1e9)

    # the planner's stale-state stop fired for the running request, during the cut
    assert result['t_stale'] is not None, f'planner_node reported no stale stop: {result}'
    detect = result['t_stale'] - result['t_cut']
    assert 0.4 < detect < CUT_S, detect
    assert result['stale_values']['event'] == 'stale_inputs'
    # after the restore: /joint_states again, a new plan accepted and executed to rest
    assert result['t_states_again'] is not None and result['executed'], result
    states_again = result['t_states_again'] - result['t_restore']
    accepted = result['t_accept'] - result['t_restore']
    values = result['new_values']
    compute = float(values['planning_time_s']) + float(values.get('smooth_build_time_s', 0.0))
    print(
        f"\nlink cut {CUT_S:g} s mid-motion: stale stop {detect * 1e3:.0f} ms after the cut; "
        f"after the restore /joint_states again in {states_again * 1e3:.0f} ms, "
        f"new plan accepted in {accepted * 1e3:.0f} ms, of which the planner computed "
        f"{compute * 1e3:.0f} ms (refused before: {result['refusals']})"
    )
    assert states_again < 5.0 and accepted < 10.0

    commands = [m for m, _ in bag[topics.JOINT_COMMAND.resolved()]]
    stamps = np.array([stamp_ns(m) for m in commands], dtype=np.int64)
    quiet = (stamps > wall_ns(result['t_stale']) + 100_000_000) & (
        stamps < wall_ns(result['t_restore'])
    )
    assert not quiet.any(), f'{int(quiet.sum())} commands streamed after the stale stop'
    # no command and no executed state breaks a limit or the clearance (independent oracle)
    checker = SafetyChecker(MODEL)
    obstacles = solids_from_markers(bag[topics.OBSTACLES.resolved()][-1][0])
    for what, msgs in (
        ('commands', commands),
        ('joint states', [m for m, _ in bag[topics.JOINT_STATES.resolved()]]),
    ):
        report = checker.check(*joint_arrays(msgs), obstacles)
        assert report.ok, (what, report.violations[:5])
    # nothing of the robot reached the operator's client during the cut: the link really was down
    assert result['longest_state_gap_s'] > 0.9 * CUT_S, result['longest_state_gap_s']


def test_static_peers_discovery_without_multicast(tmp_path, ros_domain_id):
    net = make_network()
    try:
        net.set_loss(0, ros_domain_id, drop_multicast=True)
        hosts = Hosts(net, tmp_path, static_peers=True)
        try:
            hosts.start('snake_dynamics', 'robot_node')
            hosts.start('snake_kinematics', 'ik_node')
            result = hosts.client('static', tmp_path / 'static.json', '--requests', '20')
        finally:
            hosts.stop()
        dropped = net.dropped()
    finally:
        net.down()
    assert hosts.env['ROS_STATIC_PEERS'] == ';'.join(net.addresses)
    assert all(a['level'] == OK for a in result['ik']) and len(result['ik']) == 20
    assert result['joint_states'] >= 10
    assert {'robot_node', 'ik_node'} <= set(result['nodes'])
    assert all(dropped[role] > 0 for role in net.hosts), f'multicast was not even tried: {dropped}'


def test_a_killed_runs_namespaces_are_removed_at_the_next_start(net):
    code = (
        'import time\nfrom snake_msgs_bridge.netns import HostNetwork\n'
        'n = HostNetwork().up()\nprint(n.run, flush=True)\ntime.sleep(120)\n'
    )
    proc = subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE, text=True)
    try:
        run = proc.stdout.readline().strip()
        assert run, 'the child made no network'
    finally:
        proc.kill()   # SIGKILL: no finaliser runs
        proc.wait()
    leftovers = [ns for ns in namespaces() if ns.startswith(f'{PREFIX}-{run}-')]
    assert len(leftovers) == 4, leftovers   # three hosts and the switch
    removed = remove_stale()
    assert sorted(removed) == sorted(leftovers)
    alive = set(namespaces())
    assert not alive & set(leftovers)
    # a live run (this module's network, its lock held) is left alone
    assert {h.netns for h in net.hosts.values()} | {net.switch} <= alive
