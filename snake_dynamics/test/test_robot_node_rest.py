"""
robot_node at rest returns the state it would compute, without computing it.

A robot node's states (its own stepping, with the rest short cut) are compared bit for bit
with a SimulatedRobot stepped by this test toward the same setpoints, through a motion,
the rest that follows, a new setpoint and its rest again; the published bytes are decoded
by rclpy (not by our codec).
"""
import numpy as np
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from snake_description import default_model
from snake_dynamics.dynamics import Dynamics
from snake_dynamics.robot_node import RobotNode
from snake_dynamics.simulator import SimulatedRobot
from snake_msgs_bridge.testing.probe import Probe

MODEL = default_model()


def test_rest_states_are_bit_for_bit_those_of_stepping():
    probe = Probe('robot_rest_probe')
    node = RobotNode(context=probe.context)
    try:
        oracle = SimulatedRobot(Dynamics(MODEL), 'kinematic', node.period, np.zeros(6))
        goals = [np.array([0.002, 0.1, -0.05, 0.0, 0.02, 0.0]), np.zeros(6),
                 np.clip(np.full(6, 10.0), MODEL.lower, MODEL.upper)]
        cached = 0
        for goal in goals:
            for k in range(400):   # the move, then the rest on the goal
                mine = node._step(goal, None)
                cached += node._rest is not None and mine is node._rest[1]
                want = oracle.step(goal, None)
                for a, b in zip(mine, want):
                    assert a.tobytes() == b.tobytes(), k
            assert node._rest is not None and np.array_equal(node.sim.q, goal)
        assert cached > 300   # the rest was not stepped
        raw = node._state_cdr.encode(7, mine.q, mine.v, mine.effort)
        msg = deserialize_message(raw, JointState)
        assert list(msg.name) == list(MODEL.joint_names)
        assert np.array_equal(msg.position, want.q) and np.array_equal(msg.effort, want.effort)
        # a setpoint with a velocity is always stepped
        node._step(goals[-1], np.zeros(6))
        assert node._rest is None
    finally:
        node.destroy_node()
        probe.close()
