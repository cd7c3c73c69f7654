"""
Read a demo run back from its MCAP recording and compute every reported figure.

Nothing here trusts the demo's own bookkeeping beyond `study.json` (which stamps belong to
which case): tips are recomputed by forward kinematics of the recorded IK solutions,
trajectories and torques are decoded from the recorded messages, and the executed motion's
clearance is computed from the recorded /joint_states against the recorded obstacle set.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from rclpy.serialization import deserialize_message
from snake_description import joint_positions, tip_position
from snake_description.model import RobotModel
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import status_values
from snake_msgs_bridge.joint_state import joint_state_to_arrays
from snake_msgs_bridge.markers import marker_array_to_specs
from snake_msgs_bridge.recording import read_messages
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.trajectory import joint_trajectory_to_arrays
from snake_planner.collision import clearance
from snake_planner.obstacle_markers import obstacles_from_specs

from .results import IkCase, MotionCase


class Recording:
    """Decoded messages of one run, by topic: lists of (log_time_ns, message)."""

    def __init__(self, path: Path):
        by_name = {t.resolved(): t for t in topics.ALL_TOPICS}   # recorded names are absolute
        self.by_topic: dict[str, list] = {}
        for m in read_messages(path):
            topic = by_name.get(m.topic)
            if topic is None or topic.type_name != m.type_name:
                continue
            self.by_topic.setdefault(
                m.topic, []).append((m.log_time_ns, deserialize_message(m.data, topic.msg_class)))

    def get(self, topic) -> list:
        return self.by_topic.get(topic.resolved(), [])

    def by_stamp(self, topic) -> dict[int, tuple[int, object]]:
        """{header stamp (ns): (log time, message)} (first message per stamp)."""
        out = {}
        for log_time, msg in self.get(topic):
            out.setdefault(time_to_ns(msg.header.stamp), (log_time, msg))
        return out


def load_study(run_dir: Path) -> dict:
    return json.loads((run_dir / 'study.json').read_text())


def ik_cases(rec: Recording, model: RobotModel, study: dict) -> list[IkCase]:
    requests, solutions, statuses = (
        rec.by_stamp(t) for t in (topics.IK_REQUEST, topics.IK_SOLUTION, topics.IK_STATUS))
    out = []
    for case in study['cases']:
        stamps = case['ik_stamps']
        targets = np.array([
            [requests[s][1].point.x, requests[s][1].point.y, requests[s][1].point.z]
            for s in stamps])
        Q = np.full((len(stamps), model.n_joints), np.nan)
        solve = np.full(len(stamps), np.nan)
        rtt = np.full(len(stamps), np.nan)
        for k, s in enumerate(stamps):
            if s in solutions:
                Q[k] = joint_state_to_arrays(solutions[s][1], model.joint_names).position
                rtt[k] = (solutions[s][0] - requests[s][0]) * 1e-9
            if s in statuses:
                solve[k] = float(status_values(statuses[s][1]).get('solve_time_us', 'nan')) * 1e-6
        reached = np.full_like(targets, np.nan)
        ok = np.all(np.isfinite(Q), axis=1)
        reached[ok] = tip_position(model, Q[ok])
        out.append(IkCase(case['n'], targets, reached, Q, solve, rtt))
    return out


def scene_obstacles(rec: Recording):
    """Return the last obstacle set the obstacle node published in the run."""
    sets = rec.get(topics.OBSTACLES)
    if not sets:
        return ()
    specs, _ = marker_array_to_specs(sets[-1][1], topics.BASE_FRAME)
    return obstacles_from_specs(specs)


def via_indices(tips: np.ndarray, via: np.ndarray) -> np.ndarray:
    """
    Return the trajectory sample index of each via-point, in order.

    tips: (N, 3) tip positions of the planned samples (m, base_link); via: (M, 3) via-points
    (m, base_link). The motion passes the via-points in order, so via-point i is searched for
    only at or after via-point i - 1's sample: a closed path (the paper circle starts where a
    previous case ended, at its last via-point) does not match its last via-point to the
    first sample.
    """
    out = np.zeros(len(via), dtype=int)
    start = 0
    for i, p in enumerate(via):
        start += int(np.argmin(np.linalg.norm(tips[start:] - p, axis=1)))
        out[i] = start
    return out


def motion_cases(rec: Recording, model: RobotModel, study: dict, obstacles) -> list[MotionCase]:
    plan_req, plan_status, plans = (
        rec.by_stamp(t) for t in (topics.PLAN_REQUEST, topics.PLAN_STATUS, topics.PLAN_TRAJECTORY))
    torques = rec.by_stamp(topics.DYNAMICS_TORQUES)
    torque_status = rec.by_stamp(topics.DYNAMICS_STATUS)
    states = rec.get(topics.JOINT_STATES)
    state_t = np.array([t for t, _ in states], dtype=np.int64)
    starts = [plan_req[c['plan_stamp']][0] for c in study['cases']] + [np.iinfo(np.int64).max]
    out = []
    for k, case in enumerate(study['cases']):
        values = status_values(plan_status[case['plan_stamp']][1])
        traj = joint_trajectory_to_arrays(plans[case['plan_stamp']][1], model.joint_names)
        effort = joint_trajectory_to_arrays(
            torques[case['torque_stamp']][1], model.joint_names).effort
        tvals = status_values(torque_status[case['torque_stamp']][1])
        window = (state_t >= starts[k]) & (state_t < starts[k + 1])
        executed = np.array([joint_state_to_arrays(states[i][1], model.joint_names).position
                             for i in np.flatnonzero(window)])
        req = plan_req[case['plan_stamp']][1]
        via = np.array([[p.position.x, p.position.y, p.position.z] for p in req.poses])
        tips = tip_position(model, traj.positions)
        via_index = via_indices(tips, via)
        out.append(MotionCase(
            n=case['n'], t=traj.times, q=traj.positions, qd=traj.velocities,
            qdd=traj.accelerations,
            effort=effort, dynamics_time_s=float(tvals['compute_time_us']) * 1e-6,
            plan_time_s=float(values['planning_time_s']),
            plan_time_free_s=float(case['plan_time_free_s']),
            executed_t=state_t[window] * 1e-9, executed_q=executed,
            clearance_m=clearance(
                model, executed, obstacles).distance if len(executed) else np.zeros(0),
            via_points=via, via_index=via_index, plan_values=values, other_profile=case.get(
                'other_profile', ''),
            other_circle_duration_s=float(case.get('other_circle_duration_s', 'nan')),
            other_refused=case.get('other_refused', '')))
    return out


def poses_at_via_points(model: RobotModel, case: MotionCase) -> np.ndarray:
    """Joint points (n, n_joints + 1, 3) of the planned samples nearest to each via-point."""
    return joint_positions(model, case.q[case.via_index])


def table2_rows(model: RobotModel, case: MotionCase) -> list[list[str]]:
    """
    Return the paper's Table 2 columns for a case.

    Tip (mm), joints, speed, acceleration, time, at the planned samples nearest each via-point.
    """
    tips = tip_position(model, case.q)
    # tip speed and acceleration by finite differences of the sampled tip path
    v = np.gradient(tips, case.t, axis=0)
    a = np.gradient(v, case.t, axis=0)
    rows = []
    for i, k in enumerate(case.via_index):
        rows.append([str(i + 1), *(f'{x * 1e3:.2f}' for x in tips[k]),
                     *(f'{x:.4f}' if j == 0 else f'{x:.3f}' for j, x in enumerate(case.q[k])),
                     f'{np.linalg.norm(v[k]) * 1e3:.2f}', f'{np.linalg.norm(a[k]) * 1e3:.1f}',
                     f'{case.t[k]:.3f}'])
    return rows
