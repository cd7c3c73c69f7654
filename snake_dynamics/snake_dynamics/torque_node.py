"""
torque_node: inverse-dynamics queries over topics.

A trajectory_msgs/JointTrajectory on /snake/dynamics/request (joint names in any order;
points with positions and, optionally, velocities and accelerations) is answered on
/snake/dynamics/torques by the same trajectory with `effort` filled (N for the insertion,
N*m for revolute joints), and on /snake/dynamics/status by one DiagnosticArray (OK or ERROR,
'reason', 'points', 'compute_time_us': from taking the request to the answer written);
both carry the request's header stamp. Requests are read from their CDR bytes and answers
written as CDR (snake_msgs_bridge.cdr_trajectory), not through rclpy's Python messages.
Velocities or
accelerations left empty in every point mean zero; filled in some points only, or with the
wrong number of values, the request is an ERROR ('length_mismatch'), as are NaN/inf,
unknown or missing joints, times that go backwards ('decreasing_time'; equal times, e.g.
all 0 for a batch of states, are fine: inverse dynamics does not use time) and positions
outside the joint limits.
The tip wrench (parameter `tip_wrench`, base_link, the wrench the tip exerts on the
environment) applies to every query; it may be changed at run time.

Requests are answered in arrival order, bad input never stopping the node, through a
snake_msgs_bridge.backlog.RequestBacklog (its docstring states the guarantees): beyond
`queue_depth` waiting requests (default 1000) the oldest gets an ERROR status with reason
'shed', so under a flood nothing is lost silently.
"""
from __future__ import annotations

import time

import numpy as np
from rclpy.node import Node
from snake_description.model_file import declare_model
from snake_msgs_bridge import topics
from snake_msgs_bridge.backlog import declare_queue_depth, RequestBacklog
from snake_msgs_bridge.cdr_trajectory import (decode_joint_trajectory, encode_joint_trajectory,
                                              TrajectoryView)
from snake_msgs_bridge.diagnostics import bad_stamp_status, ERROR, make_status, OK
from snake_msgs_bridge.errors import MessageError
from snake_msgs_bridge.joint_state import order_by_name
from snake_msgs_bridge.parameters import at_startup, NodeParameters
from snake_msgs_bridge.spin import spin_node
from snake_msgs_bridge.stamps import time_to_ns
from snake_msgs_bridge.topics import deeper
from snake_msgs_bridge.trajectory import joint_trajectory_to_arrays

from .dynamics import Dynamics, DynamicsInputError


class TorqueNode(Node):

    def __init__(self, **kwargs):
        super().__init__('torque_node', **kwargs)
        params = NodeParameters(self)
        declare = params.declare
        self.robot = declare_model(params)
        coupling = declare(
            'rotor_coupling',
            True,
            "Include the rotor coupling (gyroscopic) terms of the paper's "
            'Eqs. 16-19 beyond the armature k_r^2 I_m',
        )
        self.tip_wrench = None
        self._set_tip_wrench(
            declare(
                'tip_wrench',
                [0.0] * 6,
                'Wrench the tip exerts on the environment, base_link: fx, fy, fz (N), '
                'mx, my, mz (N*m); applies to every query after it is set',
                size=6,
                apply=self._set_tip_wrench,
            )
        )
        gravity = declare(
            'gravity_world',
            self.robot.gravity_world.tolist(),
            'Gravity in the world frame (m/s^2); default from the model',
            size=3,
        )
        self.dynamics = at_startup(
            'bad_parameter',
            'torque_node',
            Dynamics,
            self.robot,
            gravity_world=gravity,
            rotor_coupling=coupling,
        )
        depth = declare_queue_depth(params)

        self._torques_pub = self.create_publisher(
            topics.DYNAMICS_TORQUES.msg_class, topics.DYNAMICS_TORQUES.name,
            deeper(topics.DYNAMICS_TORQUES.qos, depth))
        self._status_pub = self.create_publisher(
            topics.DYNAMICS_STATUS.msg_class, topics.DYNAMICS_STATUS.name,
            deeper(topics.DYNAMICS_STATUS.qos, depth))
        # requests taken serialized and read straight into numpy, answers written the same
        # way (snake_msgs_bridge.cdr_trajectory): rclpy's conversion of a 100-point trajectory
        # to Python messages and back cost more than the inverse dynamics itself
        self._requests = RequestBacklog(self, topics.DYNAMICS_REQUEST, self._answer,
                                        self._status_pub, depth,
                                        shed_values=lambda view: {'points': view.n_points},
                                        decode=decode_joint_trajectory)

    def _set_tip_wrench(self, values) -> None:
        w = np.asarray(values, dtype=float)  # 6 finite values (checked by NodeParameters)
        self.tip_wrench = w if np.any(w) else None

    def _answer(self, msg: TrajectoryView) -> None:
        """Answer one request (decoded from CDR): torques and one status, or one ERROR."""
        if (bad := bad_stamp_status(self.get_name(), msg.header.stamp)) is not None:
            self._status_pub.publish(bad)   # not a ROS time: answered with the stamp as sent
            return
        stamp = time_to_ns(msg.header.stamp)
        start = time.perf_counter()
        try:
            # a set of states: inverse dynamics uses no time, so equal times (all 0) are fine
            traj = joint_trajectory_to_arrays(msg, self.robot.joint_names, require=('positions',),
                                              time_order='non_decreasing')
            zeros = np.zeros_like(traj.positions)
            qd = zeros if traj.velocities is None else traj.velocities
            qdd = zeros if traj.accelerations is None else traj.accelerations
            tau = self.dynamics.rnea_batch(traj.positions, qd, qdd, self.tip_wrench)
        except (MessageError, DynamicsInputError) as e:
            self.get_logger().error(
                f'torque query rejected ({e.reason}): {e}',
                throttle_duration_sec=1.0)
            self._status_pub.publish(make_status(self.get_name(), stamp, ERROR,
                                                 f'torque query rejected: {e}',
                                                 e.reason, {'points': msg.n_points}))
            return
        columns = np.empty_like(tau)   # the request itself, effort filled (in its joint order)
        columns[:, order_by_name(msg.joint_names, self.robot.joint_names)] = tau
        answer = encode_joint_trajectory(msg, columns)
        elapsed_us = (time.perf_counter() - start) * 1e6
        self._torques_pub.publish(answer)
        self._status_pub.publish(make_status(
            self.get_name(), stamp, OK, f'torques for {msg.n_points} points', 'ok',
            {'points': msg.n_points, 'compute_time_us': round(elapsed_us, 1),
             'max_abs_effort': float(np.abs(tau).max())}, frame_id=msg.header.frame_id))


def main(args=None) -> None:
    spin_node(TorqueNode, args, logger_name='torque_node')


if __name__ == '__main__':
    main()
