"""The finish interface: a method that takes up a nearly converged SCP iterate and ends the solve.

The SCP engine (escp_drake/scp/gusto.py) knows finishes only through this interface. After each
accepted iteration it shows every finish the iterate (:class:`Iterate`), calls ``observe``, and,
unless the iterate has converged, asks ``ready``; a ready finish makes an ``attempt``. The first
attempt whose report has ``success`` ends the solve with the report's trajectory, which must be a
solution of the problem in its own discretisation. Failed attempts cost only their time: the SCP
goes on from its own iterate.

A finish is configured by a :class:`FinishParameters` object, whose ``create()`` makes a fresh
finish for one solve (its state: attempts made, steps seen). A new finish needs a parameters class
and a finish class, and no change to the engine.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Callable, NamedTuple, Optional, Protocol

import numpy as np

from ..model.problem import Problem
from ..transcription.duals import Duals


class HingeMultipliers(NamedTuple):
    """The LEOCP's multipliers of the penalty hinges at an iterate: ``knots`` (K, P) of the knots'
    rows (``Duals.penalties``), ``intervals`` (K-1, Q) of the rows between the knots, and the
    penalty weight omega they were bound by: 0 <= lambda_kj <= weight * w_k (h_k between knots)."""

    knots: np.ndarray
    intervals: np.ndarray
    weight: float


@dataclass
class Iterate:
    """What a finish sees of the SCP after an accepted iteration.

    Args:
        problem: the problem being solved.
        iteration: the SCP iteration that was accepted.
        states, controls: the accepted iterate (K, N) and (K-1, M).
        step: its relative step, max|x - x^-| / max(1, max|x^-|) (and likewise for u).
        omega: the penalty weight after the iteration's update.
        rows_violated: the iterate violates a penalised row (beyond ``constraint_tolerance``).
        hard_dynamics: its LEOCP held the linearised dynamics hard (no virtual controls), so the
            iterate and its duals are those of the problem's own LEOCP.
        near_start: the solve started near a solution (a coarse start's answer or a replan's
            warm start), so an early attempt may pay.
        cost: the iterate's cost without the penalties (``DiscreteProblem.cost``).
        duals: the iterate's LEOCP duals, read on demand (they cost a pass over the bindings).
        penalty_multipliers: the LEOCP's hinge multipliers (:class:`HingeMultipliers`), read on demand.
    """

    problem: Problem
    iteration: int
    states: np.ndarray
    controls: np.ndarray
    step: float
    omega: float
    rows_violated: bool
    hard_dynamics: bool
    near_start: bool
    cost: float
    duals: Callable[[], Optional[Duals]]
    penalty_multipliers: Callable[[], HingeMultipliers]


class FinishReport(Protocol):
    """What one attempt did; a finish's own report class adds its figures."""

    success: bool  # its trajectory solves the problem and ends the solve
    message: str
    states: Optional[np.ndarray]
    controls: Optional[np.ndarray]
    wall_time: float
    duals: Optional[Duals]  # the KKT multipliers of the answer, which replace the iterate's (None: keep them)

    @property
    def counted(self) -> bool:
        """A real attempt (False for one stopped by a cheap screen before any work)."""


class Finish(ABC):
    """One finish in one solve. ``name`` is what ``ScpResult.finished_by`` says when it succeeds."""

    name: str = "finish"

    def observe(self, iterate: Iterate) -> None:
        """Called after every accepted iteration, before ``ready`` (default: nothing)."""

    @abstractmethod
    def ready(self, iterate: Iterate) -> bool:
        """Whether to attempt from this accepted, not yet converged iterate."""

    @abstractmethod
    def attempt(self, iterate: Iterate) -> FinishReport:
        """Try to finish from ``iterate``; its report's ``duals`` (if it has them, else None)
        replace the iterate's in the result."""


class FinishParameters(ABC):
    """A finish's settings; ``create`` makes the finish that a solve uses."""

    @abstractmethod
    def create(self) -> Finish:
        """A fresh finish, with no attempts made."""
