"""
Two stacks in one graph.

The same executables started with `--ros-args -r __ns:=/left` and `__ns:=/right` on one domain,
made to differ (robot start pose, obstacle scene, tip wrench), each answering IK, torque and plan
requests for its own robot only. Every answer a client sees under /left is the left stack's
(computed from the left robot's pose, scene and wrench), and no stamp sent to one namespace is ever
answered in the other.
"""

import dataclasses

from geometry_msgs.msg import Point, Pose, PoseArray
import numpy as np
import pytest
from snake_description import default_model, tip_position
from snake_description.paths import paper_circle
from snake_kinematics.geometric import solve
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import OK, status_level, status_values
from snake_msgs_bridge.geometry import array_to_point_stamped
from snake_msgs_bridge.joint_state import joint_state_to_arrays
from snake_msgs_bridge.markers import marker_array_to_specs
from snake_msgs_bridge.stamps import ns_to_time, time_to_ns
from snake_msgs_bridge.testing.probe import Probe
from snake_msgs_bridge.trajectory import arrays_to_joint_trajectory, joint_trajectory_to_arrays
from snake_planner.obstacle_markers import obstacles_from_specs
from snake_planner.obstacles import load_scene, scene_path

MODEL = default_model()
NAMES = MODEL.joint_names
STACKS = {
    'left': {'q0': [0.0005, 0.4, 0.5, -0.3, 0.4, 0.2], 'scene': 'empty', 'wrench': [0.0] * 6},
    'right': {
        'q0': [0.0015, -0.6, -0.4, 0.5, -0.2, 0.3],
        'scene': 'default',
        'wrench': [0.0, 0.0, 0.5, 0.0, 0.0, 0.0],
    },
}
ANSWERS = (
    topics.JOINT_STATES,
    topics.IK_SOLUTION,
    topics.IK_STATUS,
    topics.DYNAMICS_TORQUES,
    topics.DYNAMICS_STATUS,
    topics.PLAN_STATUS,
    topics.PLAN_TRAJECTORY,
    topics.OBSTACLES,
)
REQUESTS = (topics.IK_REQUEST, topics.DYNAMICS_REQUEST, topics.PLAN_REQUEST)


def within(topic, ns):
    """`topic` as seen from the root namespace when its nodes run in /<ns>."""
    return dataclasses.replace(topic, name=topic.resolved(f'/{ns}'))


@pytest.mark.system
def test_two_namespaced_stacks_answer_only_for_their_own_robot(start_node):
    for ns, s in STACKS.items():
        remap = {'__ns': f'/{ns}'}
        start_node(
            'snake_dynamics',
            'robot_node',
            params={'initial_positions': str(s['q0'])},
            remaps=remap,
        )
        start_node('snake_kinematics', 'ik_node', remaps=remap)
        start_node(
            'snake_dynamics', 'torque_node', params={'tip_wrench': str(s['wrench'])}, remaps=remap
        )
        start_node('snake_planner', 'obstacle_node', params={'scene': s['scene']}, remaps=remap)
        start_node('snake_planner', 'planner_node', remaps=remap)
    with Probe('namespaces_probe') as probe:
        got = {ns: {t.name: probe.subscribe(within(t, ns)) for t in ANSWERS} for ns in STACKS}
        for ns in STACKS:
            for t in REQUESTS:
                assert probe.wait_for_subscribers(within(t, ns), timeout=60.0), (ns, t.name)
        # nothing of either stack lives in the root namespace
        names = dict(probe.node.get_topic_names_and_types())
        for t in REQUESTS + ANSWERS:
            assert not probe.node.get_publishers_info_by_topic(t.resolved()), t.resolved()
            assert not probe.node.get_subscriptions_info_by_topic(t.resolved())
            assert all(t.resolved(f'/{ns}') in names for ns in STACKS), t.name
        assert probe.spin_until(
            lambda: all(
                len(got[ns]['joint_states']) > 20 and got[ns]['snake/obstacles'] for ns in STACKS
            ),
            30.0,
        )

        # each robot's states are its own start pose; each obstacle set its own scene
        for ns, s in STACKS.items():
            for msg in got[ns]['joint_states']:
                np.testing.assert_allclose(
                    joint_state_to_arrays(msg, NAMES).position, s['q0'], atol=1e-12
                )
            specs, _ = marker_array_to_specs(got[ns]['snake/obstacles'][-1], topics.BASE_FRAME)
            assert len(obstacles_from_specs(specs)) == len(load_scene(scene_path(s['scene'])))

        # requests with stamps unique to a namespace
        stamps = {'left': 1_000, 'right': 2_000}
        p = tip_position(MODEL, np.array([0.001, 0.1, 0.6, 0.6, -0.5, 0.4]))
        q_trq = np.array([0.001, 0.3, 0.2, -0.4, 0.5, 0.1])
        P = paper_circle(10)[:2]
        for ns in STACKS:
            k = stamps[ns]
            probe.publish(
                within(topics.IK_REQUEST, ns), array_to_point_stamped(p, k + 1, topics.BASE_FRAME)
            )
            probe.publish(
                within(topics.DYNAMICS_REQUEST, ns),
                arrays_to_joint_trajectory(NAMES, np.array([0.0]), q_trq[None, :], stamp_ns=k + 2),
            )

        def answered(ns, i, name):
            return any(time_to_ns(m.header.stamp) == stamps[ns] + i for m in got[ns][name])

        assert probe.spin_until(
            lambda: all(
                answered(ns, i, name)
                for ns in STACKS
                for i, name in ((1, 'snake/ik/status'), (2, 'snake/dynamics/status'))
            ),
            60.0,
        )
        # the seed: ik_node reads /joint_states on demand, and under load its reader may match
        # the robot's writer after the first request (answered from the default seed): asked
        # again (stamps k+90.., inside this stack's range) until an answer is seeded by it,
        # before any plan moves the robots
        seeded = {}
        for ns, s in STACKS.items():
            want = solve(MODEL, p, seed=np.array(s['q0'])).q
            for k in range(stamps[ns] + 90, stamps[ns] + 100):
                probe.publish(within(topics.IK_REQUEST, ns),
                              array_to_point_stamped(p, k, topics.BASE_FRAME))
                assert probe.spin_until(lambda: answered(ns, k - stamps[ns], 'snake/ik/solution'),
                                        30.0)
                answer = [m for m in got[ns]['snake/ik/solution']
                          if time_to_ns(m.header.stamp) == k][0]
                q = joint_state_to_arrays(answer, NAMES).position
                if np.allclose(q, want, atol=1e-9):
                    seeded[ns] = k
                    break
                probe.spin_for(0.3)
        plan_stamp = {}
        for (
            ns
        ) in STACKS:  # sent again while the planner still waits for its inputs (refused, unmoved)
            for k in range(stamps[ns] + 3, stamps[ns] + 90):
                plan = PoseArray(
                    poses=[
                        Pose(position=Point(x=float(a), y=float(b), z=float(c))) for a, b, c in P
                    ]
                )
                plan.header.frame_id, plan.header.stamp = topics.BASE_FRAME, ns_to_time(k)
                probe.publish(within(topics.PLAN_REQUEST, ns), plan)
                assert probe.spin_until(
                    lambda: answered(ns, k - stamps[ns], 'snake/plan/status'), 30.0
                )
                status = [
                    m for m in got[ns]['snake/plan/status'] if time_to_ns(m.header.stamp) == k
                ][0]
                if status_values(status)['reason'] not in ('no_obstacles', 'no_joint_state'):
                    plan_stamp[ns] = k
                    break
                probe.spin_for(0.2)
        probe.spin_for(0.5)

        torques = {}
        for ns, s in STACKS.items():
            mine = {stamps[ns] + 1, stamps[ns] + 2, plan_stamp[ns]} | set(
                range(stamps[ns] + 90, seeded.get(ns, stamps[ns] + 99) + 1))
            theirs = set().union(*(range(stamps[o], stamps[o] + 100) for o in STACKS if o != ns))
            for name, box in got[ns].items():
                if name == topics.OBSTACLES.name:  # no header: told apart by its scene above
                    continue
                seen = {time_to_ns(m.header.stamp) for m in box}
                assert not seen & theirs, f"/{ns}/{name} carried the other stack's answers"
            # IK: answered once per request, and seeded by this stack's robot (not the other's)
            ik = [
                m
                for m in got[ns]['snake/ik/solution']
                if time_to_ns(m.header.stamp) == stamps[ns] + 1
            ]
            assert len(ik) == 1
            assert ns in seeded, f"/{ns}/ik_node never answered from its own robot's state"
            # torque: this stack's wrench
            trq = [
                m
                for m in got[ns]['snake/dynamics/torques']
                if time_to_ns(m.header.stamp) == stamps[ns] + 2
            ]
            assert len(trq) == 1
            torques[ns] = np.array(trq[0].points[0].effort)
            # plan: from this stack's robot, on this stack's scene
            status = [
                m
                for m in got[ns]['snake/plan/status']
                if time_to_ns(m.header.stamp) == plan_stamp[ns]
            ]
            assert len(status) == 1 and status_level(status[0]) == OK, status[0].status[0].message
            values = status_values(status[0])
            assert values['start'] == 'joint_states'
            assert (values['min_clearance_obstacle'] == '') == (s['scene'] == 'empty'), values
            traj = [
                m
                for m in got[ns]['snake/plan/trajectory']
                if time_to_ns(m.header.stamp) == plan_stamp[ns]
            ]
            first = joint_trajectory_to_arrays(traj[-1], NAMES).positions[0]
            np.testing.assert_allclose(first, s['q0'], atol=1e-9)
            assert mine <= {
                time_to_ns(m.header.stamp)
                for name, box in got[ns].items()
                for m in box
                if name != topics.OBSTACLES.name
            }
        # the right stack's tip wrench (fz) shows in its torques only: J_v^T f
        h = 1e-7
        J = np.array(
            [
                (tip_position(MODEL, q_trq + h * e) - tip_position(MODEL, q_trq - h * e)) / (2 * h)
                for e in np.eye(6)
            ]
        ).T
        np.testing.assert_allclose(
            torques['right'] - torques['left'], J.T @ np.array([0.0, 0.0, 0.5]), atol=1e-6
        )
