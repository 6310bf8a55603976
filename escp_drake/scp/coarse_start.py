"""The coarse start: the SCP's first iterate from the same problem solved on a coarser grid.

**Why.** Far from a solution the SCP's steps are held back by the trust region, not by the
model, and each costs a full LEOCP; the same moves on a coarse grid cost a fraction as much.
Once the coarse iterate has settled, its trajectory, carried over to the fine grid, is within
the fine problem's own linear tail of its solution, and the fine SCP (with its Newton finish,
tried early after a coarse start: NewtonParameters.early_attempts) takes only the last few
iterations (docs/design.md, "The coarse start").

**What.** With ``EscpParameters.coarse_start = CoarseStartParameters()`` (the default), a
problem of at least ``min_ratio * knots`` knots is first solved on a grid of about ``knots``
(25) knots (:func:`coarse_grid`: every pointwise constraint's time must be a knot time of it; if no
nearby count qualifies, there is no coarse start):

- the coarse problem has the same system, horizon, start, constraints, cost and penalties, in
  ``discretization`` (the midpoint rule by default); its initial
  guess is the fine one restricted to the coarse grid (:func:`restrict`: states at the coarse
  times, controls averaged over each coarse interval, which keeps the displacement of the
  control-affine kinematics);
- it is solved by GuSTO alone (no Newton or shooting finish) to the relative step
  ``step_tolerance``;
- if it converged, its trajectory on the fine grid (:func:`refine`: states interpolated
  linearly in the embedding, controls held piecewise constant) is the fine SCP's first
  iterate. The interpolated states leave the manifold by O(|x_{k+1} - x_k|^2) between coarse
  knots; the fine LEOCP linearises the extended vector field there (Section II), and the
  converged fine trajectory is on the manifold as always, the dynamics being held hard from x0.
  If it did not converge, the fine SCP starts from the problem's own guess.

The coarse result is kept in ``ScpResult.coarse`` with its own history; its wall time is part of
the fine result's, and of its ``phase_times()["coarse"]``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..model.checks import finite_positive, integer_at_least
from ..model.problem import DISCRETIZATIONS, Problem


@dataclass
class CoarseStartParameters:
    """Settings of the coarse start (on by default in :class:`EscpParameters`).

    Args:
        knots: the coarse grid's number of knots, or the nearest one that has every pointwise
            constraint's time as a knot time.
        min_ratio: the coarse start runs only for problems with at least ``min_ratio * knots``
            knots (below that, the coarse iterations cost about as much as the fine ones).
        step_tolerance: the coarse SCP stops at this relative step; finer than the fine
            problem's linear tail needs gains nothing, the two grids' solutions differing by
            their discretisation error.
        max_iterations: the coarse SCP's iteration limit; past it the fine SCP starts from the
            problem's own guess.
        discretization: the coarse problem's scheme; None for the problem's own.
    """

    knots: int = 25
    min_ratio: float = 2.0
    step_tolerance: float = 1e-3
    max_iterations: int = 50
    discretization: Optional[str] = "midpoint"

    def __post_init__(self) -> None:
        integer_at_least("coarse_start.knots", self.knots, 3)
        integer_at_least("coarse_start.max_iterations", self.max_iterations, 1)
        for name in ("min_ratio", "step_tolerance"):
            finite_positive(f"coarse_start.{name}", getattr(self, name))
        if self.min_ratio < 1.0:
            raise ValueError(f"coarse_start.min_ratio must be >= 1, got {self.min_ratio!r}")
        if self.discretization is not None and self.discretization not in DISCRETIZATIONS:
            raise ValueError(
                f"coarse_start.discretization must be one of {DISCRETIZATIONS} or None, got {self.discretization!r}"
            )


def coarse_grid(problem: Problem, params: CoarseStartParameters) -> Optional[int]:
    """The coarse grid's number of knots for ``problem``, or None when there is no coarse start:
    the problem has fewer than ``min_ratio * knots`` knots, or no count within a factor 1.5 of
    ``knots`` has every pointwise constraint's time as a knot time (the nearest is taken)."""
    if problem.num_knots < params.min_ratio * params.knots:
        return None
    T = problem.horizon
    times = [float(c.time) for c in problem.constraints]
    lo, hi = max(3, int(np.ceil(params.knots / 1.5))), min(problem.num_knots - 1, int(params.knots * 1.5))
    for K in sorted(range(lo, hi + 1), key=lambda k: (abs(k - params.knots), k)):
        h = T / (K - 1)
        if all(abs(round(t / h) * h - t) <= 1e-9 * max(T, 1.0) for t in times):
            return K
    return None


def restrict(
    times: np.ndarray, X: np.ndarray, U: np.ndarray, coarse_times: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(X, U) on the grid ``times`` carried to ``coarse_times`` (same span): states interpolated
    linearly, controls averaged over each coarse interval, weighted by time."""
    Xc = np.stack([np.interp(coarse_times, times, X[:, i]) for i in range(X.shape[1])], axis=1)
    # the integral of the piecewise-constant u, differenced over the coarse intervals
    integral = np.concatenate([np.zeros((1, U.shape[1])), np.cumsum(np.diff(times)[:, None] * U, axis=0)])
    at = np.stack([np.interp(coarse_times, times, integral[:, i]) for i in range(U.shape[1])], axis=1)
    Uc = np.diff(at, axis=0) / np.diff(coarse_times)[:, None]
    return Xc, Uc


def refine(
    coarse_times: np.ndarray, Xc: np.ndarray, Uc: np.ndarray, times: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(Xc, Uc) on ``coarse_times`` carried to the finer grid ``times``: states interpolated
    linearly, each fine interval taking the control of the coarse interval its midpoint lies in."""
    X = np.stack([np.interp(times, coarse_times, Xc[:, i]) for i in range(Xc.shape[1])], axis=1)
    mid = 0.5 * (times[:-1] + times[1:])
    idx = np.clip(np.searchsorted(coarse_times, mid, side="right") - 1, 0, Uc.shape[0] - 1)
    return X, Uc[idx].copy()


def coarse_problem(problem: Problem, knots: int, params: CoarseStartParameters) -> Problem:
    """``problem`` on a uniform grid of ``knots`` knots, its guess restricted to it."""
    X, U = problem.default_guess()
    coarse_times = np.linspace(0.0, problem.horizon, knots)
    scheme = params.discretization if params.discretization is not None else problem.discretization
    from ..model.guesses import project_to_manifold

    Xc, Uc = restrict(problem.times, X, U, coarse_times)
    # the fine guess interpolated between its knots leaves the manifold by O(h^2): back onto it
    return dataclasses.replace(
        problem,
        num_knots=knots,
        discretization=scheme,
        substeps=problem.substeps if scheme == "gauss2" else 1,
        initial_guess=(project_to_manifold(problem.system, Xc), Uc),
    )
