"""Geometric inverse kinematics of the P5R snake robot over its whole redundancy family.

The core (`geometric`, `jacobian`, `batch`) imports no rclpy; `ik_node` is the ROS 2 node.
"""
from .geometric import (REASONS, BatchSolution, FamilyMember, FamilySamples, IkFamily, IkSolution,
                        UnreachableError, configuration, default_weights, ik_family, solve, solve_batch)

__all__ = ['REASONS', 'BatchSolution', 'FamilyMember', 'FamilySamples', 'IkFamily', 'IkSolution',
           'UnreachableError', 'configuration', 'default_weights', 'ik_family', 'solve', 'solve_batch']
