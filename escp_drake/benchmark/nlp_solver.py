"""SNOPT or IPOPT on a Drake ``MathematicalProgram`` under a wall-time limit: the one solve call of
the Drake peers (drake_nlp.py, drake_kto.py, drake_dircol.py).

SNOPT checks its "Time limit" only between major iterations (on the torque-driven arm it ran
148-205 s against 60 and 120), so the harness's kill past twice the limit is what bounds a trial.
"""

from __future__ import annotations

from typing import Optional

from .output import MethodOutput


def solve_program(prog, solver_name: str, time_limit: float, iteration_limit: Optional[int] = None):
    """``prog`` solved by ``solver_name`` ("snopt" or "ipopt") from its initial guess; the result.
    RuntimeError if the solver is not in this Drake build."""
    from pydrake.solvers import IpoptSolver, SnoptSolver, SolverOptions

    if solver_name not in ("snopt", "ipopt"):
        raise ValueError(f"solver_name must be 'snopt' or 'ipopt', got {solver_name!r}")
    snopt = solver_name == "snopt"
    solver = SnoptSolver() if snopt else IpoptSolver()
    if not solver.available() or not solver.enabled():
        raise RuntimeError(f"{solver_name} is not available in this Drake build")
    opts = SolverOptions()
    opts.SetOption(solver.solver_id(), "Time limit" if snopt else "max_wall_time", float(time_limit))
    if iteration_limit is not None:
        opts.SetOption(solver.solver_id(), "Major iterations limit" if snopt else "max_iter", int(iteration_limit))
    return solver.Solve(prog, None, opts)


def output_of(
    result, solver_name: str, times, states, controls, wall_time: float, dynamics_error: float, hold: str = "zoh"
) -> MethodOutput:
    """The MethodOutput of a solved program: converged when the solver reports success, else the
    solution result's name as the status."""
    ok = bool(result.is_success())
    status = "converged" if ok else str(result.get_solution_result()).split(".")[-1]
    message = f"{solver_name}: {result.get_solution_result()}"
    return MethodOutput(status, ok, -1, times, states, controls, wall_time, dynamics_error, message, hold=hold)
