"""
Drive the running stack over its topics, as a user would.

IK queries on the paper circle, plan requests through the planner (which streams to the robot),
torque queries along the planned trajectories. Returns the stamps that identify each query, by
case; the numbers themselves are read back from the MCAP recording (demo.analysis).
"""
from __future__ import annotations

import time

from geometry_msgs.msg import Pose, PoseArray
import numpy as np
from snake_msgs_bridge import topics
from snake_msgs_bridge.diagnostics import OK, status_level, status_values
from snake_msgs_bridge.geometry import array_to_point_stamped
from snake_msgs_bridge.joint_state import joint_state_to_arrays
from snake_msgs_bridge.stamps import ns_to_time, time_to_ns
from snake_msgs_bridge.testing.probe import Probe
from snake_msgs_bridge.trajectory import joint_trajectory_to_arrays

# Query identities: a case's queries are stamped CASE_STAMP * (case index + 1) + k.
CASE_STAMP = 1_000_000_000_000
# How long the first plan request waits for its answer before it is sent again (s): an
# answer written before the planner's status writer matched our reader never arrives.
FIRST_ANSWER_S = 15.0
# Plan refusals that only mean the planner has not heard its inputs yet (it just started).
WAITING_FOR_INPUTS = ('no_obstacles', 'no_joint_state')


class StudyError(RuntimeError):
    pass


class Driver:

    def __init__(self, probe: Probe, joint_names, subscribers: int = 1):
        """
        `Subscribe`.

        How many readers each query topic must have matched before a query goes out (the server,
        plus the recorder when one runs: a volatile request sent before the server's reader matched
        is lost, and across hosts matching takes longer).
        """
        self.probe = probe
        self.names = list(joint_names)
        self.ik_status = probe.subscribe(topics.IK_STATUS)
        self.plan_status = probe.subscribe(topics.PLAN_STATUS)
        self.plans = probe.subscribe(topics.PLAN_TRAJECTORY)
        self.torque_status = probe.subscribe(topics.DYNAMICS_STATUS)
        self.torques = probe.subscribe(topics.DYNAMICS_TORQUES)
        self.joint_states = probe.subscribe(topics.JOINT_STATES)
        for t in (topics.IK_REQUEST, topics.PLAN_REQUEST, topics.DYNAMICS_REQUEST):
            if not probe.wait_for_subscribers(t, subscribers, timeout=20.0):
                raise StudyError(f'nobody serves {t.name}')
        # the answers are volatile too: one written before the server's writer matched our
        # reader is lost, so wait until our graph shows each answer topic's publisher (the two
        # directions of a match are announced apart and, across lossy links, can lag apart:
        # plan_and_execute also asks again when its first request gets no answer)
        for t in (topics.IK_SOLUTION, topics.IK_STATUS, topics.PLAN_STATUS,
                  topics.PLAN_TRAJECTORY, topics.DYNAMICS_STATUS, topics.DYNAMICS_TORQUES):
            if not probe.wait_for_publishers(t, 1, timeout=20.0):
                raise StudyError(f'nobody answers on {t.name}')

    def _stamps_seen(self, box) -> set[int]:
        return {time_to_ns(m.header.stamp) for m in box}

    def ik(self, points: np.ndarray, base: int, window: int = 50, progress=None) -> list[int]:
        """One IK request per point (at most `window` outstanding); waits for every status."""
        stamps = [base + k for k in range(len(points))]
        for k, (p, stamp) in enumerate(zip(points, stamps)):
            self.probe.publish(topics.IK_REQUEST,
                               array_to_point_stamped(p, stamp, topics.BASE_FRAME))
            if progress:
                progress.step()
            if k + 1 - len(self._stamps_seen(self.ik_status) & set(stamps)) >= window:
                self.probe.spin_until(
                    lambda: k + 1 - len(self._stamps_seen(self.ik_status) & set(stamps)) < window,
                    timeout=20.0)
        want = set(stamps)
        if not self.probe.spin_until(lambda: want <= self._stamps_seen(self.ik_status),
                                     timeout=30.0):
            raise StudyError(f'{len(want - self._stamps_seen(self.ik_status))} IK requests got '
                             'no status')
        return stamps

    def _status_for(self, box, stamp: int, timeout: float):
        ok = self.probe.spin_until(lambda: stamp in self._stamps_seen(box), timeout)
        if not ok:
            return None
        return next(m for m in box if time_to_ns(m.header.stamp) == stamp)

    def plan_and_execute(self, via_points: np.ndarray, stamp: int, timeout: float = 60.0,
                         inputs_timeout: float = 10.0):
        """
        Plan through the via-points.

        Wait for the trajectory and for the robot to come to rest at its end. Returns (stamp used,
        status values, trajectory message).

        A planner that has not yet received its inputs (the latched obstacle set, a joint
        state) refuses with reason 'no_obstacles' / 'no_joint_state'; the request is then
        sent again, with the next stamp, for up to `inputs_timeout` s.
        """
        msg = PoseArray()
        msg.header.frame_id = topics.BASE_FRAME
        for p in via_points:
            pose = Pose()
            pose.position.x, pose.position.y, pose.position.z = (float(v) for v in p)
            pose.orientation.w = 1.0
            msg.poses.append(pose)
        deadline = time.monotonic() + inputs_timeout
        first = True
        while True:
            msg.header.stamp = ns_to_time(stamp)
            self.probe.publish(topics.PLAN_REQUEST, msg)
            status = self._status_for(self.plan_status, stamp,
                                      min(timeout, FIRST_ANSWER_S) if first else timeout)
            if status is None and first:
                first = False   # the first answer may be lost to a writer not yet matched
                stamp += 1
                continue
            first = False
            if status is None:
                raise StudyError(f'no plan status for the request stamped {stamp}')
            values = status_values(status)
            if status_level(status) == OK:
                break
            if values.get('reason') not in WAITING_FOR_INPUTS or time.monotonic() > deadline:
                raise StudyError(f'planning failed: {status.status[0].message}')
            self.probe.spin_for(0.2)
            stamp += 1
        traj = self._status_for(self.plans, stamp, 10.0)
        if traj is None:
            raise StudyError('the planner reported success but published no trajectory')
        arrays = joint_trajectory_to_arrays(traj, self.names)
        q_end = arrays.positions[-1]

        def at_rest_at_end() -> bool:
            if not self.joint_states:
                return False
            js = joint_state_to_arrays(self.joint_states[-1], self.names,
                                       require=('position', 'velocity'))
            return bool(np.abs(js.position - q_end).max() < 1e-6
                        and np.abs(js.velocity).max() < 1e-6)

        if not self.probe.spin_until(at_rest_at_end, timeout=float(arrays.times[-1]) + 20.0):
            raise StudyError('the robot did not come to rest at the end of the planned trajectory')
        return stamp, values, traj

    def torques_for(self, trajectory_msg, stamp: int) -> dict:
        """Torque query for a planned trajectory (same points); returns the status values."""
        trajectory_msg.header.stamp = ns_to_time(stamp)
        self.probe.publish(topics.DYNAMICS_REQUEST, trajectory_msg)
        status = self._status_for(self.torque_status, stamp, 30.0)
        if status is None or status_level(status) != OK:
            raise StudyError('torque query failed: '
                             f'{status.status[0].message if status else "no status"}')
        if self._status_for(self.torques, stamp, 10.0) is None:
            raise StudyError('the torque node reported success but published no torques')
        return status_values(status)


def wait_for_recorder(probe: Probe, started: set, timeout: float = 30.0) -> None:
    """
    Wait until the recorder hears every publisher of each recorded topic.

    Until the recorder reports a match with every publisher the graph shows on each recorded topic
    (its latched /snake/recorder/status), so no first message is missed. A recorded topic
    whose publisher is one of the `started` nodes (topics.Topic.publisher; ', '-separated
    names) also waits until the graph shows a publisher on it: endpoints are discovered after
    the node itself, and with 0 on both sides the recorder could miss a node's first messages
    (a demo report once said 'none solved': no IK answer was in its recording).
    """
    statuses = probe.subscribe(topics.RECORDER_STATUS)
    needed = {t.resolved(): 1 for t in topics.ALL_TOPICS
              if started & set(t.publisher.split(', '))}

    def matched() -> bool:
        if not statuses:
            return False
        counts = status_values(statuses[-1])
        for name in counts:
            if name == 'reason':
                continue
            publishers = probe.node.count_publishers(name)
            if publishers < needed.get(name, 0) or int(counts[name]) < publishers:
                return False
        return True

    if not probe.spin_until(matched, timeout):
        raise StudyError('the recorder did not match every publisher of the stack')
