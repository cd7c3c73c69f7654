"""
The operator's client for the multi-host tests and bench/multi_host.py.

Run as its own process on the `operator` host (`ip netns exec ... python multi_host_client.py
SCENARIO`), it talks to the stack over the links only, then writes what it saw as JSON.

It is a separate process on purpose: a process's Fast DDS keeps its first participant's
network set-up, so a test process that already ran ROS nodes on the machine's own network
cannot also be a client inside a namespace.

Scenarios (times are time.monotonic() s, the same clock in every namespace; stamps ns):
- system: IK of the paper circle (one request at a time: round trips), a plan through the
  n = 10 circle executed to rest, a torque query along it.
- linkcut: a plan through the n = 20 circle; mid-motion the robot's link is cut for
  `--cut` s (HostNetwork.attach(--net)), then restored; waits for the planner's
  stale_joint_states stop, for /joint_states again, then plans and executes a new request.
- static: IK requests and /joint_states only (discovery through ROS_STATIC_PEERS).
- ik-rtt: `--requests` IK round trips (bench).
- squeeze: /joint_states per QoS before, during and after a tbf squeeze of the robot's link.
- publish: a /joint_states flood at a fixed rate (bench: the recorder's lossless rate; this
  one runs on whichever host it is started on).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import time

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # the demo's driver

from demo.drive import Driver, StudyError, wait_for_recorder  # noqa: E402
from geometry_msgs.msg import Pose, PoseArray  # noqa: E402
import numpy as np  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from snake_description import default_model  # noqa: E402
from snake_description.paths import paper_circle  # noqa: E402
from snake_msgs_bridge import topics  # noqa: E402
from snake_msgs_bridge.diagnostics import OK, status_level, status_values  # noqa: E402
from snake_msgs_bridge.geometry import array_to_point_stamped  # noqa: E402
from snake_msgs_bridge.joint_state import (arrays_to_joint_state,  # noqa: E402
                                           joint_state_to_arrays)
from snake_msgs_bridge.netns import HostNetwork  # noqa: E402
from snake_msgs_bridge.stamps import ns_to_time, time_to_ns  # noqa: E402
from snake_msgs_bridge.testing.probe import Probe  # noqa: E402

NAMES = default_model().joint_names


def wait_for_nodes(probe: Probe, names: list[str], timeout: float) -> None:
    if not probe.spin_until(lambda: set(names) <= set(probe.node.get_node_names()), timeout):
        raise StudyError(
            f'nodes not seen in the graph: {sorted(set(names) - set(probe.node.get_node_names()))}'
        )


class IkClient:
    """IK requests one at a time; each answer's receive time, level and solution."""

    def __init__(self, probe: Probe):
        self.probe = probe
        self.solutions: dict[int, tuple[float, list]] = {}
        self.statuses: dict[int, tuple[float, int, dict]] = {}
        qos = topics.deeper(topics.IK_SOLUTION.qos, 1000)
        probe.node.create_subscription(
            topics.IK_SOLUTION.msg_class, topics.IK_SOLUTION.name, self._on_solution, qos
        )
        probe.node.create_subscription(
            topics.IK_STATUS.msg_class, topics.IK_STATUS.name, self._on_status, qos
        )

    def _on_solution(self, msg) -> None:
        self.solutions.setdefault(
            time_to_ns(msg.header.stamp),
            (time.monotonic(), joint_state_to_arrays(msg, NAMES).position.tolist()),
        )

    def _on_status(self, msg) -> None:
        self.statuses.setdefault(
            time_to_ns(msg.header.stamp),
            (
                time.monotonic(),
                status_level(msg),
                {k: str(v) for k, v in status_values(msg).items()},
            ),
        )

    def warm_up(self, stamp: int = 1, timeout: float = 30.0) -> None:
        """
        Until one request is answered on both answer topics.

        The graph shows a subscriber before it is matched, and each answer topic's writer
        matches our reader on its own (under loss one can lag the other by seconds).
        """
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.probe.publish(
                topics.IK_REQUEST,
                array_to_point_stamped([0.19, 0.02, 0.13], stamp, topics.BASE_FRAME),
            )
            if self.probe.spin_until(
                    lambda: stamp in self.solutions and stamp in self.statuses, 1.0):
                return
            stamp += 1
        raise StudyError('ik_node answered no request')

    def round_trips(self, points: np.ndarray, base: int, timeout: float = 60.0) -> list[dict]:
        out = []
        for k, p in enumerate(points):
            stamp = base + k
            t0 = time.monotonic()
            self.probe.publish(
                topics.IK_REQUEST, array_to_point_stamped(p, stamp, topics.BASE_FRAME)
            )
            self.probe.spin_until(
                lambda: stamp in self.solutions and stamp in self.statuses, timeout
            )
            sol, st = self.solutions.get(stamp), self.statuses.get(stamp)
            out.append(
                {
                    'stamp': stamp,
                    'target': [float(v) for v in p],
                    'rtt_s': (sol[0] - t0) if sol else None,
                    'position': sol[1] if sol else None,
                    'level': st[1] if st else None,
                    'values': st[2] if st else None,
                }
            )
        return out


def pose_array(points: np.ndarray, stamp: int) -> PoseArray:
    msg = PoseArray()
    msg.header.frame_id = topics.BASE_FRAME
    msg.header.stamp = ns_to_time(stamp)
    for p in points:
        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = (float(v) for v in p)
        pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


def system(probe: Probe, args) -> dict:
    nodes = ['description_node', 'robot_node', 'ik_node', 'torque_node', 'obstacle_node',
             'planner_node', 'recorder']
    wait_for_nodes(probe, nodes, args.timeout)
    wait_for_recorder(probe, set(nodes))
    ik = IkClient(probe)
    driver = Driver(probe, NAMES, subscribers=2)  # the server and the recorder
    if not probe.spin_until(lambda: driver.joint_states, timeout=args.timeout):
        raise StudyError('no /joint_states from robot_node')
    ik.warm_up()
    t_ik = time.monotonic()
    answers = ik.round_trips(paper_circle(args.requests), 1_000_000)
    t_plan = time.monotonic()
    plan_stamp, values, traj = driver.plan_and_execute(paper_circle(10), 2_000_000)
    t_torque = time.monotonic()
    tvals = driver.torques_for(traj, 3_000_000)
    torques = next(m for m in driver.torques if time_to_ns(m.header.stamp) == 3_000_000)
    return {
        'ik': answers,
        'ik_s': t_plan - t_ik,
        'plan_stamp': plan_stamp,
        'plan_values': {k: str(v) for k, v in values.items()},
        'plan_points': len(traj.points),
        'plan_s': t_torque - t_plan,
        'torque_values': {k: str(v) for k, v in tvals.items()},
        'torque_points': len(torques.points),
        'torque_s': time.monotonic() - t_torque,
    }


def status_for(probe: Probe, box: list, stamp: int, timeout: float):
    """Return the first message of `box` stamped `stamp`, spinning up to `timeout` s, or None."""

    def find():
        return next((m for m in box if time_to_ns(m.header.stamp) == stamp), None)

    probe.spin_until(lambda: find() is not None, timeout)
    return find()


def linkcut(probe: Probe, args) -> dict:
    net = HostNetwork.attach(args.net)
    nodes = ['description_node', 'robot_node', 'obstacle_node', 'planner_node', 'recorder']
    wait_for_nodes(probe, nodes, args.timeout)
    wait_for_recorder(probe, set(nodes))
    driver = Driver(probe, NAMES, subscribers=2)  # the server and the recorder
    # (callback time, stamp, DDS reception time ns) of every /joint_states: the link's gap is
    # measured from the middleware's reception times (a loaded client's callbacks lag by
    # up to 0.3 s, which shortened the measured 2 s gap to 1.7 s in a full run)
    states: list[tuple[float, int, int]] = []
    probe.node.create_subscription(
        topics.JOINT_STATES.msg_class,
        topics.JOINT_STATES.name,
        lambda m, info: states.append((time.monotonic(), time_to_ns(m.header.stamp),
                                       int(info.get('received_timestamp') or 0)
                                       or time.time_ns())),
        topics.JOINT_STATES.qos,
    )
    if not probe.spin_until(lambda: driver.joint_states, timeout=args.timeout):
        raise StudyError('no /joint_states from robot_node')
    # a first plan (executed to rest) proves the stack is up, its inputs received
    first_stamp, _, _ = driver.plan_and_execute(paper_circle(5), 4_000_000)
    stamp = 5_000_000
    probe.publish(topics.PLAN_REQUEST, pose_array(paper_circle(20), stamp))
    status = status_for(probe, driver.plan_status, stamp, 30.0)
    if status is None or status_level(status) != OK:
        raise StudyError(f'the plan to cut was not accepted: {status}')
    duration = float(status_values(status)['motion_duration_s'])

    def moving() -> bool:
        js = joint_state_to_arrays(
            driver.joint_states[-1], NAMES, require=('position', 'velocity')
        )
        return bool(np.abs(js.velocity).max() > 1e-3)

    if not probe.spin_until(moving, 10.0):
        raise StudyError('the robot did not start moving')
    probe.spin_for(min(0.4, duration / 4))
    t_cut = time.monotonic()
    net.cut('robot')
    stale = None

    def stale_stop() -> bool:
        nonlocal stale
        for m in driver.plan_status:
            if (
                time_to_ns(m.header.stamp) == stamp
                and status_values(m).get('reason') == 'stale_joint_states'
            ):
                stale = (time.monotonic(), {k: str(v) for k, v in status_values(m).items()})
                return True
        return False

    probe.spin_until(stale_stop, args.cut)
    probe.spin_until(lambda: False, t_cut + args.cut - time.monotonic())
    t_restore = time.monotonic()
    net.restore('robot')
    n_before = len(states)
    probe.spin_until(lambda: len(states) > n_before, 20.0)
    t_states = states[n_before][0] if len(states) > n_before else None
    if stale is None:  # the status may have come during the wait
        stale_stop()
    # a new plan, sent again (new stamp) while the planner still counts the states as stale
    new_stamp, t_accept, refusals, new_values = 6_000_000, None, [], {}
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        probe.publish(topics.PLAN_REQUEST, pose_array(paper_circle(10), new_stamp))
        st = status_for(probe, driver.plan_status, new_stamp, 10.0)
        if st is not None and status_level(st) == OK:
            t_accept = time.monotonic()
            new_values = {k: str(v) for k, v in status_values(st).items()}
            break
        refusals.append(status_values(st).get('reason') if st is not None else 'no status')
        probe.spin_for(0.1)
        new_stamp += 1
    executed = False
    if t_accept is not None:
        traj = status_for(probe, driver.plans, new_stamp, 10.0)
        q_end = np.array([list(p.positions) for p in traj.points])[-1]

        def at_rest() -> bool:
            js = joint_state_to_arrays(
                driver.joint_states[-1], NAMES, require=('position', 'velocity')
            )
            return bool(
                np.abs(js.position - q_end).max() < 1e-6 and np.abs(js.velocity).max() < 1e-6
            )

        executed = probe.spin_until(at_rest, 30.0)
    gaps = np.diff([r * 1e-9 for _, _, r in states]) if len(states) > 1 else np.zeros(0)
    return {
        'first_stamp': first_stamp,
        'cut_stamp': stamp,
        'motion_duration_s': duration,
        't_cut': t_cut,
        't_restore': t_restore,
        't_stale': stale[0] if stale else None,
        'stale_values': stale[1] if stale else None,
        't_states_again': t_states,
        'new_stamp': new_stamp,
        't_accept': t_accept,
        'refusals': refusals,
        'new_values': new_values,
        'executed': executed,
        'longest_state_gap_s': float(gaps.max()) if gaps.size else None,
    }


def static(probe: Probe, args) -> dict:
    wait_for_nodes(probe, ['robot_node', 'ik_node'], args.timeout)
    states = probe.subscribe(topics.JOINT_STATES)
    ik = IkClient(probe)
    ik.warm_up()
    answers = ik.round_trips(paper_circle(args.requests), 1_000_000)
    probe.spin_until(lambda: len(states) >= 10, 10.0)
    return {
        'ik': answers,
        'joint_states': len(states),
        'nodes': sorted(probe.node.get_node_names()),
    }


def ik_rtt(probe: Probe, args) -> dict:
    wait_for_nodes(probe, ['ik_node'], args.timeout)
    ik = IkClient(probe)
    ik.warm_up()
    probe.spin_for(0.5)
    answers = ik.round_trips(
        np.vstack([paper_circle(100)] * (args.requests // 100 + 1))[: args.requests], 1_000_000
    )
    return {'rtt_s': [a['rtt_s'] for a in answers], 'ok': sum(a['level'] == OK for a in answers)}


def squeeze(probe: Probe, args) -> dict:
    """
    Read /joint_states reliably and best-effort, before, during and after a tbf squeeze.

    /joint_states as a reliable (the stack's QoS) and a best-effort reader see it: clean for
    --phase s, through a tbf of --rate on the robot's link for 2 --phase s, clean again.
    """
    net = HostNetwork.attach(args.net)
    nodes = ['robot_node', 'recorder']
    wait_for_nodes(probe, nodes, args.timeout)
    wait_for_recorder(probe, set(nodes))
    seen: dict[str, list] = {'reliable': [], 'best_effort': []}
    qos = {
        'reliable': topics.JOINT_STATES.qos,
        'best_effort': QoSProfile(
            depth=topics.JOINT_STATES.qos.depth,
            history=HistoryPolicy.KEEP_LAST,
            reliability=ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.VOLATILE,
        ),
    }
    for name, q in qos.items():
        probe.node.create_subscription(
            topics.JOINT_STATES.msg_class,
            topics.JOINT_STATES.name,
            lambda m, box=seen[name]: box.append((time.time_ns(), time_to_ns(m.header.stamp))),
            q,
        )
    if not probe.spin_until(lambda: all(seen.values()), args.timeout):
        raise StudyError('no /joint_states')
    phases = {'clean_start': time.time_ns()}
    probe.spin_for(args.phase)
    phases['squeezed_start'] = time.time_ns()
    net.limit_rate('robot', args.rate)
    try:
        probe.spin_for(2 * args.phase)
    finally:
        net.clear_rate('robot')
    phases['after_start'] = time.time_ns()
    probe.spin_for(args.phase)
    phases['end'] = time.time_ns()
    return {'seen': seen, 'phases': phases, 'rate': args.rate}


def publish(probe: Probe, args) -> dict:
    """
    Publish --count /joint_states at --pub-rate Hz; return the achieved rate.

    --count /joint_states at --pub-rate Hz (stamp = sequence number), reliable keeping
    --depth, once a subscriber is matched; the achieved rate.
    """
    pub = probe.node.create_publisher(
        topics.JOINT_STATES.msg_class, topics.JOINT_STATES.name, topics.reliable(args.depth)
    )
    if not probe.spin_until(lambda: pub.get_subscription_count() >= 1, args.timeout):
        raise StudyError('no subscriber')
    probe.spin_for(0.5)
    msg = arrays_to_joint_state(
        NAMES, np.zeros(len(NAMES)), np.zeros(len(NAMES)), np.zeros(len(NAMES))
    )
    start, k = time.perf_counter(), 0
    while k < args.count:
        due = min(args.count, int((time.perf_counter() - start) * args.pub_rate) + 1)
        for k in range(k, due):
            msg.header.stamp.sec, msg.header.stamp.nanosec = 1, k
            pub.publish(msg)
        k = due
        time.sleep(0.001)
    elapsed = time.perf_counter() - start
    probe.spin_for(2.0)  # repairs
    return {'achieved': args.count / elapsed}


SCENARIOS = {
    'system': system,
    'linkcut': linkcut,
    'static': static,
    'ik-rtt': ik_rtt,
    'squeeze': squeeze,
    'publish': publish,
}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    p.add_argument('scenario', choices=sorted(SCENARIOS))
    p.add_argument('--out', type=Path, required=True, help='JSON file to write')
    p.add_argument(
        '--net',
        default='',
        help="HostNetwork.spec of the hosts (linkcut: to cut the robot's link)",
    )
    p.add_argument('--requests', type=int, default=100, help='IK requests')
    p.add_argument('--cut', type=float, default=2.0, help='how long the link stays cut (s)')
    p.add_argument('--timeout', type=float, default=60.0, help='wait for the stack (s)')
    p.add_argument('--phase', type=float, default=3.0, help='squeeze: length of a phase (s)')
    p.add_argument('--rate', default='1mbit', help='squeeze: tbf rate')
    p.add_argument('--count', type=int, default=10000, help='publish: messages')
    p.add_argument('--pub-rate', type=float, default=5000.0, help='publish: messages per second')
    p.add_argument('--depth', type=int, default=100, help='publish: writer history depth')
    args = p.parse_args()
    # the two clocks at one instant: monotonic times below convert to ROS stamps (system time)
    result: dict = {'scenario': args.scenario, 'clock': [time.monotonic(), time.time_ns()]}
    try:
        with Probe(f"{args.scenario.replace('-', '_')}_client") as probe:
            result.update(SCENARIOS[args.scenario](probe, args))
    except StudyError as e:
        result['error'] = str(e)
    args.out.write_text(json.dumps(result))
    return 1 if 'error' in result else 0


if __name__ == '__main__':
    sys.exit(main())
