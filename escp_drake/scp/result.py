"""The result of a solve: the trajectory, its status (Corollary 1) and the per-iteration history."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ..transcription.duals import Duals  # noqa: F401 (the result carries the LEOCP's duals)


# a dynamics residual above this makes the states and controls no trajectory of the system
DYNAMICS_SAYS_TRAJECTORY = 1e-6


class Status(enum.Enum):
    """Termination of E-SCP. The first three are the outcomes of Corollary 1."""

    CONVERGED = "converged"  # x_{k+1} = x_k to the step tolerance: a PMP stationary point
    OMEGA_MAX_EXCEEDED = "omega_max_exceeded"  # omega > omega_max: only soft state constraints hold
    ITERATION_LIMIT = "iteration_limit"  # the sequence was still moving when the budget ran out
    TIME_LIMIT = "time_limit"
    SOLVER_FAILURE = "solver_failure"  # a convex subproblem failed; the last good iterate is returned
    STALLED = "stalled"  # no candidate was ever accepted: the returned trajectory is the initial guess
    UNSAFE = "unsafe"  # stationary, but a penalised row fails between the knots on a finer check than its rows


@dataclass
class IterationRecord:
    """One SCP iteration. Times are wall-clock seconds of each phase of this iteration."""

    iteration: int
    accepted: bool
    cost: float  # true discrete cost of the candidate, without the penalty
    penalty: float  # integral of G_b (unweighted) at the candidate
    leocp_cost: float  # optimal value of the convex subproblem
    delta: float  # trust region used for this subproblem
    omega: float  # penalty weight used for this subproblem
    rho: float
    step: float  # relative step max|x - x_k| / max(1, max|x_k|) (with controls likewise)
    dynamics_error: float  # max |r_k| of the nonlinear discrete dynamics at the candidate
    manifold_error: float  # max |E(x)| at the candidate
    time_linearize: float
    time_constraints: float  # penalised constraints and pointwise constraints
    time_update: float  # writing coefficients into the program
    time_solve: float
    note: str = ""
    slack: float = 0.0  # max |v| of the LEOCP's virtual controls (elastic mode, leocp.py); 0 when hard
    # the second-order LEOCP (transcription/lagrangian_hessian.py): the Finsler weight rho and the shift
    # delta its curvature needed to be convex (0, 0: the Lagrangian's Hessian as it is; nan: first order)
    hessian_rho: float = float("nan")
    hessian_shift: float = float("nan")
    time_curvature: float = 0.0

    @property
    def time_total(self) -> float:
        return self.time_linearize + self.time_constraints + self.time_update + self.time_solve


@dataclass
class FinishAttempt:
    """One attempt of a finish (escp_drake/finish/base.py): its name, the SCP iteration it started
    from, and its report."""

    finish: str
    iteration: int
    report: object


@dataclass
class ScpResult:
    status: Status
    message: str
    times: np.ndarray  # (K,)
    states: np.ndarray  # (K, N)
    controls: np.ndarray  # (K-1, m); control k is held over [t_k, t_{k+1})
    iterations: int
    cost: float
    penalty: float
    dynamics_error: float
    manifold_error: float
    constraint_errors: list[float]  # max |G^i(x(t_i))| per pointwise constraint
    history: list[IterationRecord] = field(default_factory=list)
    duals: Optional[Duals] = None
    wall_time: float = 0.0
    omega: float = 0.0
    delta: float = 0.0
    finished_by: str = "scp"  # "scp", or the name of the finish that ended the solve ("newton", "shooting")
    finishes: list = field(default_factory=list)  # a FinishAttempt per attempt of every finish, in order
    coarse: Optional["ScpResult"] = None  # the coarse start's solve (escp_drake/scp/coarse_start.py), if any

    @property
    def converged(self) -> bool:
        return self.status is Status.CONVERGED

    def trajectory(self):
        """The answer as a :class:`escp_drake.model.trajectory.Trajectory` (times, states, controls, cost)."""
        from ..model.trajectory import Trajectory

        return Trajectory(self.times, self.states, self.controls, self.cost)

    def state_trajectory(self):
        """The knot states as a Drake ``PiecewisePolynomial``, linear between the knots (a
        first-order hold, as Drake's ``ReconstructStateTrajectory`` of a transcription without
        derivatives): x(t_k) = states[k]; between the knots it is the chord, not the flow."""
        from pydrake.trajectories import PiecewisePolynomial

        return PiecewisePolynomial.FirstOrderHold(np.asarray(self.times, dtype=float), self.states.T)

    def input_trajectory(self):
        """The controls as a Drake ``PiecewisePolynomial`` held over each interval (a zero-order
        hold): u(t) = controls[k] on [t_k, t_{k+1}), the way the solve and the Simulator's
        validation apply them."""
        from pydrake.trajectories import PiecewisePolynomial

        U = np.vstack([self.controls, self.controls[-1:]])  # the hold's value at the last break
        return PiecewisePolynomial.ZeroOrderHold(np.asarray(self.times, dtype=float), U.T)

    def attempts(self, finish: str) -> list:
        """The reports of the finish named ``finish``, in order."""
        return [a.report for a in self.finishes if a.finish == finish]

    def phase_times(self) -> dict[str, float]:
        """Total seconds per phase over all iterations, and each finish's attempts' when there were any."""
        keys = ("time_linearize", "time_constraints", "time_update", "time_solve")
        phases = {k[5:]: float(sum(getattr(r, k) for r in self.history)) for k in keys}
        for name in dict.fromkeys(a.finish for a in self.finishes):
            phases[name] = float(sum(r.wall_time for r in self.attempts(name)))
        if self.coarse is not None:
            phases["coarse"] = float(self.coarse.wall_time)
        return phases

    def summary(self) -> str:
        phases = self.phase_times()
        lines = [
            f"status            {self.status.value}  ({self.message})"
            if self.message
            else f"status            {self.status.value}",
            f"iterations        {self.iterations}"
            + (
                f"  (and {self.coarse.iterations} on the coarse start's {self.coarse.times.size} knots)"
                if self.coarse is not None
                else ""
            ),
            f"cost              {self.cost:.6g}"
            + (
                f"  (NOT a trajectory: its dynamics are violated by {self.dynamics_error:.1e})"
                if not self.dynamics_error <= DYNAMICS_SAYS_TRAJECTORY
                else ""
            ),
            f"penalty (G_b)     {self.penalty:.3e}",
            f"dynamics error    {self.dynamics_error:.3e}",
            f"manifold error    {self.manifold_error:.3e}",
            f"goal error        {max(self.constraint_errors, default=0.0):.3e}",
            *(
                [
                    f"finished by       {self.finished_by} ("
                    + ", ".join(
                        f"{sum(not r.success for r in counted)} failed {name} attempts"
                        for name, counted in (
                            (name, [r for r in self.attempts(name) if r.counted])
                            for name in dict.fromkeys(a.finish for a in self.finishes)
                        )
                        if counted
                    )
                    + ")"
                ]
                if self.finishes
                else []
            ),
            f"wall time         {self.wall_time:.3f} s  "
            + "  ".join(f"{k} {v * 1e3:.1f} ms" for k, v in phases.items()),
        ]
        return "\n".join(lines)
