"""
Regenerate the recorded runs the replay tests use (test/test_replay_runs.py).

Regenerate the recorded runs the replay tests use (test/test_replay_runs.py):

    ./snake exec python test/data/make_recordings.py [RUN ...]

(SNAKE_RECORDING_LOGS=<folder> keeps the nodes' logs there.) Each run starts the real
executables as processes on a private ROS domain, warms them up if needed (outside the
recording), starts the `recorder` executable, waits until it is matched on every topic, and
drives the nodes with a probe, one query at a time (each query waits for its status, then
20 ms more). It writes test/data/<run>.mcap and test/data/recordings.yaml (for each run:
the nodes and parameters, which topics are queries and which answer them, the state
inputs, and what the comparison may ignore). When behaviour changes on purpose, rerun it
and review the diff of the outputs (the replay tests print what differs).
"""
from __future__ import annotations

import os
from pathlib import Path
import sys
import tempfile
import time

from geometry_msgs.msg import Point, Pose, PoseArray
import numpy as np
from rclpy.duration import Duration
from snake_description import default_model
from snake_description.paths import paper_circle
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import status_values
from snake_msgs_bridge.geometry import array_to_point_stamped
from snake_msgs_bridge.joint_state import arrays_to_joint_state
from snake_msgs_bridge.markers import MarkerSpec, specs_to_marker_array
from snake_msgs_bridge.recording import summarize
from snake_msgs_bridge.stamps import ns_to_time, time_to_ns
from snake_msgs_bridge.testing.isolation import isolate_environment, lease_domain, NodeProcess
from snake_msgs_bridge.testing.probe import Probe
from snake_msgs_bridge.trajectory import arrays_to_joint_trajectory
import yaml

DATA = Path(__file__).resolve().parent
MODEL = default_model()
NAMES = list(MODEL.joint_names)
T0 = 1_000_000_000_000        # stamps of the queries: T0 + k ns (their identity)
QUERY_GAP_S = 0.02            # pause after each answer: a replay at 4x still paces its queries


def point(p, k, frame=topics.BASE_FRAME):
    return array_to_point_stamped(p, T0 + k, frame)


def ik_queries():
    """
    Return the paper circle (n = 20), then bad input.

    NaN, inf, wrong frame, out of reach, core.
    """
    queries = [point(p, k) for k, p in enumerate(paper_circle(20))]
    bad = [point([float('nan'), 0.0, 0.1], 100), point([0.2, float('inf'), 0.1], 101),
           point([0.19, 0.02, 0.13], 102, frame='world'), point([1.0, 1.0, 1.0], 103),
           point([MODEL.dh_a[1], 0.0, MODEL.dh_d[0]], 104)]
    return [(topics.IK_REQUEST, q) for q in queries + bad]


def _cycloid_request(q0, q1, duration, n, k):
    t = np.linspace(0.0, duration, n)
    tau = t / duration
    s = tau - np.sin(2 * np.pi * tau) / (2 * np.pi)
    sd = (1 - np.cos(2 * np.pi * tau)) / duration
    sdd = 2 * np.pi * np.sin(2 * np.pi * tau) / duration ** 2
    dq = np.asarray(q1) - np.asarray(q0)
    return arrays_to_joint_trajectory(NAMES, t, q0 + s[:, None] * dq, sd[:, None] * dq,
                                      sdd[:, None] * dq, stamp_ns=T0 + k)


def torque_queries():
    """
    Return the torque queries: cycloidal moves, a static pose, a set of states, bad input.

    Cycloidal moves between poses (the paper's time law), a static pose, a set of states (all times
    0), then bad input.
    """
    q_a = np.array([0.0, 0.2, 0.6, -0.4, 0.3, -0.2])
    q_b = np.array([0.002, -0.5, -0.3, 0.8, -0.6, 0.4])
    good = [_cycloid_request(np.zeros(6), q_a, 0.6, 31, 0), _cycloid_request(q_a, q_b, 0.8, 41, 1),
            arrays_to_joint_trajectory(NAMES, [0.0], [q_b], stamp_ns=T0 + 2),
            # a set of states: every time_from_start 0 (inverse dynamics uses no time)
            arrays_to_joint_trajectory(NAMES, np.zeros(3), [np.zeros(6), q_a, q_b],
                                       velocities=[np.zeros(6), q_b - q_a, q_a], stamp_ns=T0 + 3)]
    nan = _cycloid_request(np.zeros(6), q_a, 0.6, 5, 100)
    nan.points[2].positions[3] = float('nan')
    unknown = _cycloid_request(np.zeros(6), q_a, 0.6, 5, 101)
    unknown.joint_names[5] = 'elbow'
    short = _cycloid_request(np.zeros(6), q_a, 0.6, 5, 102)
    short.points[1].velocities = short.points[1].velocities[:4]
    backwards = _cycloid_request(np.zeros(6), q_a, 0.6, 5, 103)
    backwards.points[3].time_from_start = backwards.points[1].time_from_start
    outside = arrays_to_joint_trajectory(NAMES, [0.0], [MODEL.upper + 0.1], stamp_ns=T0 + 104)
    return [(topics.DYNAMICS_REQUEST, q) for q in good + [nan, unknown, short, backwards, outside]]


def _plan_request(points, k, frame=topics.BASE_FRAME):
    msg = PoseArray()
    msg.header.frame_id = frame
    msg.header.stamp = ns_to_time(T0 + k)
    msg.poses = [Pose(position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))) for p in points]
    return msg


def _update(specs, k):
    return specs_to_marker_array(specs, T0 + k, topics.BASE_FRAME)


def plan_queries():
    """
    Return the default scene.

    Plan through circle points, add an obstacle, plan again, bad input.
    """
    circle = paper_circle(10)
    pose = np.eye(4)
    pose[:3, 3] = [0.2, 0.05, 0.13]
    blocker = MarkerSpec(ns='extra', id=1, action='add', kind='sphere', scale=np.full(3, 0.012),
                         pose=pose)
    bad_box = MarkerSpec(ns='extra', id=2, action='add', kind='box',
                         scale=np.array([0.01, -0.01, 0.01]), pose=np.eye(4))
    return [
        (topics.PLAN_REQUEST, _plan_request(circle[:3], 0)),
        (topics.OBSTACLES_UPDATE, _update([blocker], 1)),
        (topics.PLAN_REQUEST, _plan_request(circle[3:6], 2)),
        (topics.OBSTACLES_UPDATE, _update([bad_box], 3)),
        (topics.PLAN_REQUEST, _plan_request([[0.2, float('nan'), 0.1]], 100)),
        (topics.PLAN_REQUEST, _plan_request(circle[:2], 101, frame='world')),
        (topics.PLAN_REQUEST, _plan_request([[0.2, 0.02, 0.13], [1.0, 0.0, 0.1]], 102)),
    ]


RUNS = {
    'ik_queries': {
        'nodes': [('snake_kinematics', 'ik_node', {})],
        'queries': [(topics.IK_REQUEST, [topics.IK_SOLUTION, topics.IK_STATUS])],
        'state': [], 'ignore_keys': ['solve_time_us'], 'ignore_fields': [], 'make': ik_queries},
    'torque_queries': {
        'nodes': [('snake_dynamics', 'torque_node', {})],
        'queries': [(topics.DYNAMICS_REQUEST, [topics.DYNAMICS_TORQUES, topics.DYNAMICS_STATUS])],
        'state': [], 'ignore_keys': ['compute_time_us'], 'ignore_fields': [],
        'make': torque_queries},
    'plan_scene': {
        'nodes': [('snake_planner', 'obstacle_node', {'scene': 'default'}),
                  ('snake_planner', 'planner_node', {})],
        'queries': [(topics.PLAN_REQUEST, [topics.PLAN_TRAJECTORY, topics.PLAN_STATUS]),
                    (topics.OBSTACLES_UPDATE, [topics.OBSTACLES_STATUS])],
        'state': [topics.JOINT_STATES],
        # the planning time is in the values and in the status sentence; request_seq counts
        # the node's requests since it started (the warm-up's too); start says whether the
        # last motion still ran when a request came ('preempted') or had ended: the replay's
        # pacing decides (a loaded replay's late queries found request 2's motion over)
        'ignore_keys': ['planning_time_s', 'request_seq', 'start'], 'ignore_fields': ['message'],
        'make': plan_queries,
        # out of reach: answered without a motion once the planner has obstacles and a state
        'warm_up': {'query': topics.PLAN_REQUEST, 'status': topics.PLAN_STATUS,
                    'message': _plan_request([[1.0, 0.0, 0.1]], -1),
                    'not_ready': ('no_obstacles', 'no_joint_state', 'stale_joint_states')}},
}


def _warm_up(probe: Probe, spec: dict, live: dict[str, list]) -> None:
    """
    Wait until the nodes are ready for the recorded queries.

    Until the nodes are ready (e.g. the planner holds the latched obstacle set and a joint state,
    which discovery may delay by seconds): a query outside the recording is repeated until its
    status reason is none of spec['warm_up']['not_ready'].
    """
    warm = spec.get('warm_up')
    if warm is None:
        return
    query, status_topic, msg = warm['query'], warm['status'], warm['message']
    box = live[status_topic.name]
    assert probe.wait_for_subscribers(query, timeout=30.0), f'{query.name}: no node'

    def ready() -> bool:
        before = len(box)
        probe.publish(query, msg)
        if not probe.spin_until(lambda: len(box) > before, 5.0):
            return False
        return status_values(box[-1])['reason'] not in warm['not_ready']

    deadline = time.monotonic() + 60.0
    while not ready():
        assert time.monotonic() < deadline, f'nodes not ready: {status_values(box[-1])}'
        probe.spin_for(0.5)


def _wait_for_recorder(probe: Probe, recorded: list[str]) -> None:
    """
    Wait until the recorder hears a publisher on every recorded topic.

    Until the recorder reports (its latched status) a match with a publisher on every recorded
    topic, so no first message is missed.
    """
    statuses = probe.subscribe(topics.RECORDER_STATUS)

    def matched() -> bool:
        # the recorder reports resolved names (/snake/...); the registry's are relative
        return bool(statuses) and all(
            int(status_values(statuses[-1]).get('/' + t.lstrip('/'), 0)) >= 1
            for t in recorded)

    assert probe.spin_until(matched, 30.0), \
        f'recorder not matched: {statuses and status_values(statuses[-1])}'


def record(name: str, spec: dict, logs: Path) -> dict:
    out = DATA / f'{name}.mcap'
    out.unlink(missing_ok=True)
    query_topics = [q for q, _ in spec['queries']]
    answers_of = {q.name: answers for q, answers in spec['queries']}
    answer_topics = [a for _, answers in spec['queries'] for a in answers]
    recorded = [t.name for t in [*query_topics, *answer_topics, *spec['state']]]
    nodes = [NodeProcess(pkg, exe, logs / f'{name}-{exe}.log', params=params)
             for pkg, exe, params in spec['nodes']]
    recorder = None
    try:
        with Probe(f'make_{name}') as probe:
            live = {a.name: probe.subscribe(a) for a in answer_topics}
            for t in [*query_topics, *spec['state']]:         # the node
                assert probe.wait_for_subscribers(t, timeout=30.0), f'{t.name}: node missing'
            if spec['state']:
                state = arrays_to_joint_state(NAMES, np.zeros(6), stamp_ns=1)
                probe.node.create_timer(0.05, lambda: probe.publish(topics.JOINT_STATES, state))
                probe.spin_for(0.5)
            _warm_up(probe, spec, live)                    # before the recorder: not recorded
            listed = '[' + ','.join(f"'{t}'" for t in recorded) + ']'
            recorder = NodeProcess('snake_msgs_bridge', 'recorder', logs / f'{name}-recorder.log',
                                   params={'output': str(out), 'topics': listed})
            for t in [*query_topics, *spec['state']]:         # the node and the recorder
                assert probe.wait_for_subscribers(t, count=2, timeout=30.0), \
                    f'{t.name}: recorder missing'
            for t in answer_topics:                              # the probe and the recorder
                assert probe.spin_until(lambda: probe.node.count_subscribers(t.name) >= 2,
                                        30.0), t.name
            _wait_for_recorder(probe, recorded)
            for topic, msg in spec['make']():
                stamp = (time_to_ns(msg.markers[0].header.stamp)
                         if topic is topics.OBSTACLES_UPDATE else time_to_ns(msg.header.stamp))
                status_topic = answers_of[topic.name][-1]
                box = live[status_topic.name]
                before = len(box)
                probe.publish(topic, msg)
                assert probe.spin_until(
                    lambda: len(box) > before, 30.0), f'no status for {topic.name} {stamp}'
                status = box[-1]
                assert time_to_ns(status.header.stamp) == stamp
                values = status_values(status)
                print(f'{name}: {topic.name} {stamp - T0}: {values["reason"]}', file=sys.stderr)
                # let the streamed motion finish: start from rest
                if 'motion_duration_s' in values:
                    probe.spin_for(float(values['motion_duration_s']) + 0.2)
                probe.spin_for(QUERY_GAP_S)
            for t in query_topics:                 # the recorder has every query
                assert probe.publisher(t).wait_for_all_acked(Duration(seconds=10.0)), t.name
            probe.spin_for(0.5)                    # and the last answers have reached it
    finally:
        if recorder is not None:
            assert recorder.stop() == 0, (logs / f'{name}-recorder.log').read_text()
        for node in nodes:
            node.stop()
    print(summarize(out).text(), file=sys.stderr)
    return {'file': out.name,
            'nodes': [{'package': p, 'executable': e, 'params': params} for p, e,
                      params in spec['nodes']],
            'queries': {q.resolved(): [a.resolved() for a in answers] for q,
                        answers in spec['queries']},
            'state': [t.resolved() for t in spec['state']],   # the recorded (absolute) names
            'ignore_keys': spec['ignore_keys'], 'ignore_fields': spec['ignore_fields']}


def main(names: list[str]) -> None:
    lease = lease_domain()
    isolate_environment(lease.domain_id)
    index_path = DATA / 'recordings.yaml'
    index = yaml.safe_load(index_path.read_text()) if index_path.exists() else {}
    keep = os.environ.get('SNAKE_RECORDING_LOGS')   # a folder to keep the nodes' logs in
    with tempfile.TemporaryDirectory() as tmp:
        logs = Path(keep or tmp)
        logs.mkdir(parents=True, exist_ok=True)
        for name in names or list(RUNS):
            index[name] = record(name, RUNS[name], logs)
    index_path.write_text('# written by test/data/make_recordings.py; do not edit by hand\n'
                          + yaml.safe_dump(index, sort_keys=True))
    lease.release()


if __name__ == '__main__':
    main(sys.argv[1:])
