"""The KKT Newton finish in a solve: when to attempt (the contact set settled, the step small) and
the attempt itself (escp_drake/finish/newton/method.py)."""

from __future__ import annotations

from typing import Optional

import numpy as np

from ..base import Finish, Iterate
from .active_set import contact_set
from .method import kkt_newton
from .parameters import NewtonParameters, NewtonReport


class NewtonFinish(Finish):
    """The KKT Newton finish in one solve (the rules of :class:`NewtonParameters`).

    A regular attempt needs the LEOCP's contact set settled for ``settled`` accepted iterations;
    after a coarse start, ``early_attempts`` may come before that. After a failed real attempt
    of either kind the next of that kind waits for the step to halve."""

    name = "newton"

    def __init__(self, params: NewtonParameters):
        self.params = params
        self.reports: list[NewtonReport] = []
        self._contacts: Optional[frozenset] = None
        self._settled = 0  # accepted iterations for which the contact set has held
        self._regular_step = np.inf  # the step at the last failed regular attempt
        self._early_step = np.inf  # the step at the last failed early attempt
        self._early = False  # the attempt that ``ready`` announced is an early one
        self._steps: list[float] = []  # the accepted iterations' relative steps

    def observe(self, iterate: Iterate) -> None:
        self._steps.append(iterate.step)
        p = iterate.problem
        lam = iterate.penalty_multipliers()
        now = contact_set(
            (lam.knots, lam.intervals), lam.weight, p.knot_weights, self.params.contact_tolerance, p.steps
        )
        self._settled = self._settled + 1 if now == self._contacts else 0
        self._contacts = now

    def _made(self, early: bool) -> int:
        return sum(r.counted and r.early == early for r in self.reports)

    def ready(self, iterate: Iterate) -> bool:
        nw = self.params
        if iterate.step > nw.trigger_step or iterate.rows_violated or not iterate.hard_dynamics:
            return False
        settled = self._settled >= nw.settled
        regular = settled and iterate.step <= 0.5 * self._regular_step and self._made(False) < nw.max_attempts
        early = (
            not settled
            and iterate.near_start
            and iterate.step <= 0.5 * self._early_step
            and self._made(True) < nw.early_attempts
        )
        self._early = early
        return regular or early

    SLOW_TAIL = 0.9  # a contraction of the SCP's steps above this makes the attempts patient

    def tail_rate(self) -> float:
        """The SCP's recent contraction r: the median ratio of the last three accepted steps (at most 0.99)."""
        s = self._steps[-4:]
        ratios = [b / a for a, b in zip(s[:-1], s[1:]) if a > 0.0]
        return min(float(np.median(ratios)), 0.99) if ratios else 0.0

    def reach(self, step: float) -> float:
        """The distance scale of the answer's guard, in relative steps: the last step, or twice the
        distance the SCP's geometric tail has still to go, 2 step / (1 - r) / max_distance, whichever
        is larger. A slowly contracting SCP (r near 1) is far from its limit although its step is small."""
        r = self.tail_rate()
        return step if r <= 0.0 else max(step, 2.0 * step / (1.0 - r) / self.params.max_distance)

    def attempt(self, iterate: Iterate) -> NewtonReport:
        report = kkt_newton(
            iterate.problem,
            iterate.states,
            iterate.controls,
            iterate.duals(),
            iterate.omega,
            self.params,
            self.reach(iterate.step),
            iterate.cost,
            iterate.iteration,
            patient=self.tail_rate() > self.SLOW_TAIL,
        )
        report.early = self._early
        self.reports.append(report)
        if not report.success and report.counted:
            if report.early:
                self._early_step = iterate.step
            else:
                self._regular_step = iterate.step
        return report
