"""Convex solvers selectable by name, with the tolerances hard dynamics need (Remark 1).

The converged iterate satisfies the linearised dynamics only to the solver's feasibility
tolerance, and that error becomes manifold error, so the defaults are tight. Far from a
solution, where the next linearisation replaces the answer anyway, the SCP loosens them
(``EscpParameters.loose_tolerance``, ``ConvexSolver.loosen_tolerances``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from pydrake.solvers import ClarabelSolver, GurobiSolver, MosekSolver, OsqpSolver, SolverInterface, SolverOptions

# name -> (constructor, supports cones, default options)
_SOLVERS = {
    "clarabel": (
        ClarabelSolver,
        True,
        {"tol_feas": 1e-11, "tol_gap_abs": 1e-11, "tol_gap_rel": 1e-11, "max_iter": 200},
    ),
    "osqp": (
        OsqpSolver,
        False,
        {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 40000, "polishing": 1},
    ),
    # Commercial solvers: selectable where Drake was built with them and a licence is found.
    "mosek": (MosekSolver, True, {}),
    "gurobi": (GurobiSolver, True, {}),
}

SOLVER_NAMES = tuple(_SOLVERS)


# the options that ConvexSolver.loosen_tolerances switches, per solver
_TOLERANCE_KEYS = {"clarabel": ("tol_feas", "tol_gap_abs", "tol_gap_rel")}

# the option that ConvexSolver.prepare switches by whether the program has cones, per solver
_REFINEMENT_KEY = {"clarabel": "iterative_refinement_enable"}


@dataclass
class ConvexSolver:
    name: str
    solver: SolverInterface
    options: SolverOptions
    supports_cones: bool
    tight: dict = field(default_factory=dict)  # the configured values of the switchable tolerances
    loose: Optional[float] = None  # the tolerance now in force instead of them (None: the configured ones)
    refinement_key: Optional[str] = None  # the option prepare() switches (None: the user set it, or no such option)
    refining: Optional[bool] = None  # its value now in force (None: the solver's default)

    def prepare(self, prog) -> None:
        """Set the options that depend on the program's kind before solving ``prog``.

        Clarabel's iterative refinement of its KKT solves is off for a program without cones
        (a QP, which every screened LEOCP near convergence is) and on for one with them: on a QP
        the unrefined solves reach the same iterates and residuals, and on cones they do not
        (docs/benchmarks.md, "Where the time goes")."""
        if self.refinement_key is None:
            return
        cones = bool(
            prog.lorentz_cone_constraints()
            or prog.rotated_lorentz_cone_constraints()
            or prog.exponential_cone_constraints()
            or prog.positive_semidefinite_constraints()
        )
        if cones != self.refining:
            self.options.SetOption(self.solver.solver_id(), self.refinement_key, int(cones))
            self.refining = cones

    def loosen_tolerances(self, tolerance: Optional[float]) -> None:
        """Solve with ``tolerance`` for the switchable tolerances (Clarabel's feasibility and gap
        tolerances), or with the configured ones again for None. A no-op for other solvers and
        for tolerances the user set in ``solver_options``."""
        if tolerance == self.loose or not self.tight:
            return
        for key, value in self.tight.items():
            self.options.SetOption(self.solver.solver_id(), key, value if tolerance is None else max(tolerance, value))
        self.loose = tolerance


def make_solver(name: str, overrides: dict | None = None) -> ConvexSolver:
    """The Drake solver called ``name`` with the project's options, updated by ``overrides``."""
    if not isinstance(name, str) or name.lower() not in _SOLVERS:
        raise ValueError(f"parameters.convex.name = {name!r} is not a known solver; choose one of {SOLVER_NAMES}")
    ctor, cones, defaults = _SOLVERS[name.lower()]
    solver = ctor()
    if not solver.available() or not solver.enabled():
        raise ValueError(
            f"parameters.convex.name = {name!r} is not available here (Drake build or licence missing); "
            f"use 'clarabel' or 'osqp'"
        )
    opts = SolverOptions()
    values = {**defaults, **(overrides or {})}
    for key, value in values.items():
        if isinstance(value, bool):
            value = int(value)
        opts.SetOption(solver.solver_id(), key, value)
    tight = {k: float(values[k]) for k in _TOLERANCE_KEYS.get(name.lower(), ()) if k not in (overrides or {})}
    key = _REFINEMENT_KEY.get(name.lower())
    refinement = key if key is not None and key not in (overrides or {}) else None
    return ConvexSolver(name.lower(), solver, opts, cones, tight, refinement_key=refinement)


def failure_message(result) -> str:
    """The solver's own words for a failed solve."""
    msg = str(result.get_solution_result())
    try:
        details = result.get_solver_details()
        status = getattr(details, "status", None)
        if status is None:
            status = getattr(details, "status_val", None)
        if status is not None:
            msg += f" (solver status: {status})"
    except Exception:  # details are optional; the SolutionResult alone is still the message
        pass
    return msg
