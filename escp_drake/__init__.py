"""escp_drake: embedded sequential convex programming (E-SCP) for trajectory optimisation on manifolds, on Drake.

Bonalli, Bylard, Cauligi, Lew, Pavone, "Trajectory Optimization on Manifolds: A
Theoretically-Guaranteed Embedded Sequential Convex Programming Approach", RSS 2019.
"""

from .model.control_set import Ball, ControlSet
from .model.cost import Cost
from .model.guesses import constraint_point, fit_controls, interpolated_guess, project_to_manifold
from .scp.gusto import GustoSolver, solve
from .finish.kkt_newton import NewtonParameters, NewtonReport, kkt_newton
from .scp.parameters import ConvexSolverParameters, GustoParameters, ScpParameters
from .scp.coarse_start import CoarseStartParameters
from .finish.base import Finish, FinishParameters, Iterate
from .model.penalty import FunctionPenalty, StateConstraintPenalty
from .model.pointwise import PointwiseConstraint, euclidean_rows, linear_constraint, quaternion_rows, torus_rows
from .model.problem import Problem
from .scp.result import Duals, FinishAttempt, IterationRecord, ScpResult, Status
from .finish.shooting import ShootingParameters, ShootingReport, shoot
from .model.system import EmbeddedSystem

__version__ = "0.1.0"

__all__ = [
    "Ball",
    "CoarseStartParameters",
    "ConvexSolverParameters",
    "Finish",
    "FinishAttempt",
    "FinishParameters",
    "Iterate",
    "ScpParameters",
    "ControlSet",
    "Cost",
    "Duals",
    "EmbeddedSystem",
    "FunctionPenalty",
    "GustoParameters",
    "GustoSolver",
    "IterationRecord",
    "NewtonParameters",
    "NewtonReport",
    "PointwiseConstraint",
    "Problem",
    "ScpResult",
    "ShootingParameters",
    "ShootingReport",
    "StateConstraintPenalty",
    "Status",
    "euclidean_rows",
    "linear_constraint",
    "quaternion_rows",
    "kkt_newton",
    "shoot",
    "solve",
    "torus_rows",
    "constraint_point",
    "fit_controls",
    "interpolated_guess",
    "project_to_manifold",
]
