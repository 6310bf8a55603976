"""escp_drake: embedded sequential convex programming (E-SCP) for trajectory optimisation on manifolds, on Drake.

Bonalli, Bylard, Cauligi, Lew, Pavone, "Trajectory Optimization on Manifolds: A
Theoretically-Guaranteed Embedded Sequential Convex Programming Approach", RSS 2019.
"""

from .model.control_set import Ball, ControlSet
from .model.cost import Cost
from .model.guesses import constraint_point, fit_controls, interpolated_guess, project_to_manifold
from .model.penalty import FunctionPenalty, LinearPenalty, PenaltyBase, StateConstraintPenalty
from .model.pointwise import PointwiseConstraint, euclidean_rows, linear_constraint, quaternion_rows, torus_rows
from .model.problem import Problem
from .model.system import EmbeddedSystem
from .model.trajectory import Trajectory
from .scp.escp_solver import EscpSolver, solve
from .scp.parameters import ConvexSolverParameters, EscpParameters, GustoParameters
from .scp.coarse_start import CoarseStartParameters
from .scp.result import Duals, FinishAttempt, IterationRecord, ScpResult, Status
from .finish.base import Finish, FinishParameters, HingeMultipliers, Iterate
from .finish.newton import NewtonParameters, NewtonReport
from .finish.shooting import ShootingParameters, ShootingReport

__version__ = "0.1.0"  # the one source: pyproject.toml reads it

__all__ = [
    # the model: the system, its manifold and control set, the problem
    "EmbeddedSystem",
    "ControlSet",
    "Ball",
    "Problem",
    "Cost",
    "PointwiseConstraint",
    "linear_constraint",
    "euclidean_rows",
    "quaternion_rows",
    "torus_rows",
    "StateConstraintPenalty",
    "PenaltyBase",
    "FunctionPenalty",
    "LinearPenalty",
    # guesses
    "interpolated_guess",
    "constraint_point",
    "fit_controls",
    "project_to_manifold",
    # the solve and its settings
    "solve",
    "EscpSolver",
    "EscpParameters",
    "GustoParameters",
    "ConvexSolverParameters",
    "CoarseStartParameters",
    # the finishes
    "Finish",
    "FinishParameters",
    "Iterate",
    "HingeMultipliers",
    "NewtonParameters",
    "NewtonReport",
    "ShootingParameters",
    "ShootingReport",
    # the answer
    "ScpResult",
    "Trajectory",
    "Status",
    "IterationRecord",
    "FinishAttempt",
    "Duals",
]
