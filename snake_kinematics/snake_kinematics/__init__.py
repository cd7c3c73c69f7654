"""
Geometric inverse kinematics of the P5R snake robot over its whole redundancy family.

The core (every module but `ik_node`) imports no rclpy; `ik_node` is the ROS 2 node.
Module map and kernel: docs/kinematics.md.
"""
from .geometric import (BatchSolution, configuration, default_weights, family_samples,
                        FamilyMember, FamilySamples, ik_family, IkFamily, IkSolution, IkSolver,
                        REASONS, solve, solve_batch, UnreachableError)

__all__ = ['REASONS', 'BatchSolution', 'FamilyMember', 'FamilySamples', 'IkFamily', 'IkSolution',
           'IkSolver', 'UnreachableError', 'configuration', 'default_weights', 'family_samples',
           'ik_family',
           'solve', 'solve_batch']
