"""escp_drake: embedded sequential convex programming (E-SCP) for trajectory optimisation on manifolds, on Drake.

Bonalli, Bylard, Cauligi, Lew, Pavone, "Trajectory Optimization on Manifolds: A
Theoretically-Guaranteed Embedded Sequential Convex Programming Approach", RSS 2019.
"""

from .control_set import Ball, ControlSet
from .cost import Cost
from .guesses import constraint_point, fit_controls, interpolated_guess, project_to_manifold
from .gusto import GustoSolver, solve
from .kkt_newton import NewtonParameters, NewtonReport, kkt_newton
from .parameters import GustoParameters
from .penalty import FunctionPenalty, StateConstraintPenalty
from .pointwise import PointwiseConstraint, euclidean_rows, linear_constraint, quaternion_rows, torus_rows
from .problem import Problem
from .result import Duals, IterationRecord, ScpResult, Status
from .shooting import ShootingParameters, ShootingReport, shoot
from .system import EmbeddedSystem

__version__ = "0.1.0"

__all__ = [
    "Ball",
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
