"""The KKT Newton finish's settings (:class:`NewtonParameters`) and what one attempt reports
(:class:`NewtonReport`); the method itself is escp_drake/finish/newton/method.py."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Optional

import numpy as np

from ...model.checks import finite_positive, integer_at_least
from ...transcription.duals import Duals
from ..base import FinishParameters

if TYPE_CHECKING:
    from .finish import NewtonFinish


@dataclass
class NewtonParameters(FinishParameters):
    """Settings of the KKT Newton finish (on by default in :class:`EscpParameters`).

    Args:
        trigger_step: try after an accepted SCP iteration whose relative step is at most
            this, and whose iterate keeps every penalised row.
        settled: ... and only once the LEOCP's contact set (the hinge rows with a multiplier
            above ``contact_tolerance * omega * w_k``) has stayed the same for this many accepted
            iterations: before that, Newton's contact guess is wrong and it fails.
        max_attempts: attempts per solve. After a failed attempt, the next one waits until
            the step has halved.
        early_attempts: after a coarse start (escp_drake/scp/coarse_start.py), attempts before the
            contact set has settled, from the first accepted iteration whose step is at most
            ``trigger_step``: the fine SCP starts close to its solution. A failed early attempt
            neither counts among ``max_attempts`` nor delays the others; the next early one
            waits for the step to halve.
        max_iterations: Newton iterations per round of an attempt.
        chord_residual: below this residual, an iteration first tries a chord step: the full step
            with the round's last factorisation of J_F, one evaluation of F instead of new
            Hessians and a new LU. It is kept if
            it cuts the residual tenfold, else the iteration is a Newton step as usual.
        tolerance: convergence bound on the infinity norm of F, its gradient rows divided by
            max(1, |grad J|). Tight, because every dynamics residual left adds to the manifold
            error along the knots.
        floor_tolerance: a residual at most this is accepted where Newton stops decreasing it
            (rounding: the gradient rows are sums of many terms).
        start_residual: an attempt whose |F| at the iterate exceeds this stops there (one
            evaluation, a few ms), far from where Newton converges.
        contact_band: rows with g > -contact_band at the iterate are contact candidates
            (in the penalty's units: metres for signed distances).
        contact_tolerance: so are rows whose LEOCP hinge multiplier exceeds this fraction of
            omega w_k.
        bound_tolerance: relative distance to a bound, or to a ball's radius, that makes it active.
        rounds: active-set corrections per attempt.
        max_distance: the answer must lie within this many last SCP steps of the iterate
            (relative, like the step).
        fd_step: the difference step of the Hessians.
    """

    trigger_step: float = 3e-2
    settled: int = 2
    max_attempts: int = 4
    early_attempts: int = 1
    max_iterations: int = 10
    chord_residual: float = 1e-6
    tolerance: float = 1e-13
    floor_tolerance: float = 1e-10
    start_residual: float = 2e-2
    contact_band: float = 5e-3
    contact_tolerance: float = 1e-6
    bound_tolerance: float = 1e-6
    rounds: int = 3
    max_distance: float = 20.0
    fd_step: float = 1e-6

    def __post_init__(self) -> None:
        for name, minimum in (
            ("settled", 0),
            ("early_attempts", 0),
            ("max_attempts", 1),
            ("max_iterations", 1),
            ("rounds", 1),
        ):
            integer_at_least(f"newton.{name}", getattr(self, name), minimum)
        for name in (
            "trigger_step",
            "chord_residual",
            "tolerance",
            "floor_tolerance",
            "start_residual",
            "contact_band",
            "contact_tolerance",
            "bound_tolerance",
            "max_distance",
            "fd_step",
        ):
            finite_positive(f"newton.{name}", getattr(self, name))
        if self.floor_tolerance < self.tolerance:
            raise ValueError(
                f"newton.floor_tolerance must be >= newton.tolerance = {self.tolerance!r}, got {self.floor_tolerance!r}"
            )

    def create(self) -> "NewtonFinish":
        from .finish import NewtonFinish  # the finish reads these parameters

        return NewtonFinish(self)


@dataclass
class NewtonReport:
    """What one attempt did. ``success`` means its trajectory was accepted."""

    success: bool
    message: str
    scp_iteration: int = 0
    screened: bool = False  # stopped at once: the residual at the iterate was above start_residual
    early: bool = False  # an early attempt (NewtonParameters.early_attempts)
    iterations: int = 0  # Newton iterations over all rounds
    chord_steps: int = 0  # of which chord steps (NewtonParameters.chord_residual)
    residuals: list = field(
        default_factory=list
    )  # the scaled residual |F| at the start of each round and after each iteration
    candidates: int = 0  # contact candidates in the last round
    contacts: int = 0  # candidates that touch (lambda > 0) at the answer
    cost: float = np.nan
    states: Optional[np.ndarray] = None
    controls: Optional[np.ndarray] = None
    duals: Optional[Duals] = None  # the KKT multipliers, in the LEOCP's (Drake's) convention
    wall_time: float = 0.0

    @property
    def counted(self) -> bool:
        return not self.screened
