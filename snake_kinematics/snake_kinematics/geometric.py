"""
Exact geometric IK of the P5R snake robot: the public API in one place.

Exact geometric inverse kinematics of the P5R snake robot over its whole redundancy family:
the public API in one place (the names other packages import).

The construction is the paper's Section 3.2.1 (construction.py); the admissible h-sets
come from closed-form limit crossings (intervals.py); the default policy (policy.py, with
newton.py) picks the admissible member closest to a seed; `IkSolver` (solver.py) holds a
model's precomputed state and runs the kernels compiled (compiled.py) or as the plain
Python / numpy reference (batch.py). See docs/kinematics.md for the module map.

- `IkSolver(model, compiled=True)` with .solve, .solve_batch, .family, .configuration
- `ik_family(model, target, insertion=None) -> IkFamily`
- `configuration(model, target, branch, elbows, h, insertion) -> q (6,)`
- `solve(model, target, seed=None, weights=None, score=None, insertion=None) -> IkSolution`
- `solve_batch(model, targets (N, 3), seeds=None, ...) -> BatchSolution`
- `UnreachableError(ValueError)` with `.reason`, `.distance_to_workspace_m`, `.nearest_point`

Units SI, joint vectors ordered as `model.joint_names`, targets in base_link. No rclpy.
"""
from __future__ import annotations

from .chain import default_weights, GeometricChain
from .errors import REASONS, UnreachableError
from .family import FamilyMember, FamilySamples, IkFamily
from .newton import NEWTON_ITERS
from .solution import BatchSolution, IkSolution
from .solver import (configuration, family_samples, family_samples_many, ik_family, IkSolver,
                     solve, solve_batch, solver_of)

__all__ = [
    'UnreachableError', 'REASONS', 'FamilyMember', 'FamilySamples', 'IkFamily', 'IkSolution',
    'BatchSolution', 'ik_family', 'family_samples', 'family_samples_many', 'configuration',
    'solve', 'solve_batch',
    'default_weights',
    'chain_of', 'GeometricChain', 'IkSolver', 'solver_of', 'NEWTON_ITERS',
]


def chain_of(model) -> GeometricChain:
    """
    Return the GeometricChain of a RobotModel (that of solver_of(model)).

    The GeometricChain of a RobotModel (that of solver_of(model), so the kernels are
    ready after this call); ValueError if the model is not a prismatic + plane + four equal
    parallel bends chain.
    """
    return solver_of(model).chain
