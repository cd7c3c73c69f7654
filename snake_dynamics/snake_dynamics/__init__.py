"""
Dynamics of the P5R snake robot: pinocchio core, reference Newton-Euler, joint-limit tracker.

Core modules (`dynamics`, `reference`, `tracker`, `simulator`) have no rclpy import; the
nodes (`torque_node`, `robot_node`) are thin wrappers over them.
"""
