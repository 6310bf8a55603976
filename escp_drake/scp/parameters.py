"""The parameters of a solve, grouped by what they configure, in one :class:`EscpParameters`.

GuSTO's own settings (:class:`GustoParameters`; Bonalli et al. 2019, as run by the E-SCP paper):

- trust region, per knot, in squared state units (``trust_region``):
  ``"penalty"`` (default, the paper's ref:Cost_k): omega_tr * h(||x - x_k||^2 - Delta) with
  h(s) = max(0, s), written exactly with a slack and a rotated Lorentz cone (conic solver);
  ``"hard"``: ||x - x_k||^2 <= Delta; ``"quadratic"``: (w_k / Delta) ||x - x_k||^2, a
  proximal term, so the LEOCP is a QP that OSQP can solve; there Delta is a weight, not a
  radius. 0 < Delta <= delta0.
- acceptance ratio rho = (sum of |nonlinear - linearised| over the dynamics residuals and
  the knots' hinge sums G_b) / (sum of |linearised|), as in the authors' code (trust_region.py).
  rho > rho1 rejects the candidate and sets Delta = beta_fail * min(Delta, max_k ||x_k - x_k^-||^2)
  (from the step taken: shrinking a Delta that did not bind gives the same candidate back),
  and raises omega_tr by gamma_fail if the candidate also left the penalty trust region.
  rho < rho0 accepts it and grows Delta by beta_succ up to delta0, if the region held the
  step back (max_k ||x_k - x_k^-||^2 >= Delta / 4); in between, accepts it. A candidate that
  lands next to the iterate before the current one with a step as long as the last is a
  cycle, and is rejected like rho > rho1. An accepted candidate whose LEOCP slacks are
  non-zero while the trust region did not bind (omega too weak, not the region) raises omega
  by gamma_fail, and so does a stationary point that violates the rows.
- termination (Corollary 1): omega > omega_max -> only soft constraints hold; a relative
  step max|x - x_k| / max(1, max|x_k|) (and likewise for u) below step_tolerance ->
  stationary point; max_iterations, or the solve's time_limit.
- virtual controls (``virtual_control``, on): when a hard LEOCP fails (its linearisation
  about a poor iterate infeasible), the dynamics and pointwise rows get l1-penalised slacks at
  ``virtual_weight * omega`` per unit (leocp.py, elastic mode), so that the SCP moves on; the
  slacks leave the program again after the first accepted step whose slack is at most
  ``slack_tolerance``, and a stationary point with slack raises omega, so a converged answer
  has the dynamics hard (no slack variable in its rows).

The convex solver (:class:`ConvexSolverParameters`): ``loose_tolerance`` is the LEOCP's
tolerance while the last accepted relative step exceeds ``loose_step``, where its answer only
sets the next linearisation point; after, the solver's own tolerances. None: the solver's
throughout.

The coarse start (:class:`CoarseStartParameters`, on; None to start from the problem's guess):
a problem of 50 knots or more is first solved on a grid of about 25, and the fine SCP starts
from that trajectory (coarse_start.py).

The finishes (``finishes``, escp_drake/finish/): after an accepted iteration, each in turn may
try to end the solve; the result's ``finished_by`` says which did. By default the KKT Newton
finish: GuSTO's own tail converges only linearly. ``ShootingParameters()`` adds the paper's
shooting method (Section IV), warm-started from the duals.

Why each default is what it is: docs/design.md, "The defaults".
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ..finish.base import FinishParameters
from ..finish.newton import NewtonParameters
from ..model.checks import finite_positive, integer_at_least
from .coarse_start import CoarseStartParameters

TRUST_REGIONS = ("penalty", "hard", "quadratic")
SECOND_ORDER_FORMS = ("reduced", "finsler")


def _numbers(prefix: str, obj, names: tuple, optional: tuple = ()) -> None:
    """Each field a real number (not a bool, not a string), so that the checks after compare
    numbers and a wrong type names its field."""
    for name in names + optional:
        v = getattr(obj, name)
        if v is None and name in optional:
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise ValueError(f"{prefix}.{name} must be a number{' or None' if name in optional else ''}, got {v!r}")


def _flag(prefix: str, obj, name: str) -> None:
    if not isinstance(getattr(obj, name), bool):
        raise ValueError(f"{prefix}.{name} must be True or False, got {getattr(obj, name)!r}")


@dataclass
class GustoParameters:
    """GuSTO's own settings: the trust region, the penalty weight, acceptance, termination and the
    virtual controls (see this module's docstring for each)."""

    delta0: float = 0.5
    omega0: float = 10.0
    omega_max: float = 1e10
    rho0: float = 0.1
    rho1: float = 0.3
    beta_succ: float = 2.0
    beta_fail: float = 0.5
    gamma_fail: float = 5.0
    max_iterations: int = 100
    step_tolerance: float = 1e-6
    trust_region_tolerance: float = 1e-6
    constraint_tolerance: float = 1e-6
    trust_region: str = "penalty"
    virtual_control: bool = True
    virtual_weight: float = 100.0
    slack_tolerance: float = 1e-8

    def __post_init__(self) -> None:
        f = "parameters.gusto"
        _numbers(
            f,
            self,
            (
                "delta0",
                "omega0",
                "omega_max",
                "rho0",
                "rho1",
                "beta_succ",
                "beta_fail",
                "gamma_fail",
                "step_tolerance",
                "trust_region_tolerance",
                "constraint_tolerance",
                "virtual_weight",
                "slack_tolerance",
            ),
        )
        _flag(f, self, "virtual_control")
        for name in ("delta0", "omega0", "omega_max", "beta_succ", "gamma_fail", "step_tolerance"):
            finite_positive(f"{f}.{name}", getattr(self, name))
        for name in ("trust_region_tolerance", "constraint_tolerance"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"{f}.{name} must be finite and >= 0, got {v!r}")
        if not 0.0 <= self.rho0 <= self.rho1:
            raise ValueError(f"{f}.rho0 = {self.rho0} and rho1 = {self.rho1} must satisfy 0 <= rho0 <= rho1")
        if not 0.0 < self.beta_fail < 1.0:
            raise ValueError(f"{f}.beta_fail must be in (0, 1), got {self.beta_fail!r}")
        if self.beta_succ < 1.0 or self.gamma_fail <= 1.0:
            raise ValueError(
                f"{f}.beta_succ must be >= 1 and gamma_fail > 1, got {self.beta_succ!r}, {self.gamma_fail!r}"
            )
        if self.omega0 < 1.0 or self.omega0 > self.omega_max:
            raise ValueError(f"{f}.omega0 must be in [1, omega_max], got {self.omega0!r}")
        integer_at_least(f"{f}.max_iterations", self.max_iterations, 1)
        finite_positive(f"{f}.virtual_weight", self.virtual_weight)
        finite_positive(f"{f}.slack_tolerance", self.slack_tolerance)
        if self.trust_region not in TRUST_REGIONS:
            raise ValueError(f"{f}.trust_region must be one of {TRUST_REGIONS}, got {self.trust_region!r}")


@dataclass
class ConvexSolverParameters:
    """The convex solver of the LEOCPs: its name ("clarabel", "osqp", ...; transcription/solvers.py),
    its options, the loose tolerance far from a solution (this module's docstring), and what the
    LEOCP leaves out of the program until it can bind: the bounds and balls of U
    (``screen_controls``) and the trust region's cones (``screen_trust_region``). Screening is exact
    (a left-out term that binds is added and the LEOCP solved again); off, every term is in."""

    name: str = "clarabel"
    options: dict = field(default_factory=dict)
    loose_tolerance: Optional[float] = 1e-6
    loose_step: float = 0.05
    screen_controls: bool = True
    screen_trust_region: bool = True

    def __post_init__(self) -> None:
        f = "parameters.convex"
        if not isinstance(self.name, str):
            raise ValueError(f"{f}.name must be a solver name, got {self.name!r}")
        if not isinstance(self.options, dict):
            raise ValueError(f"{f}.options must be a dict, got {type(self.options).__name__}")
        _numbers(f, self, ("loose_step",), ("loose_tolerance",))
        if self.loose_tolerance is not None:
            finite_positive(f"{f}.loose_tolerance", self.loose_tolerance)
        finite_positive(f"{f}.loose_step", self.loose_step)
        _flag(f, self, "screen_controls")
        _flag(f, self, "screen_trust_region")


def _default_finishes() -> tuple:
    return (NewtonParameters(),)


@dataclass
class SecondOrderParameters:
    """The LEOCP with the Lagrangian's curvature, convexified only where it must be
    (transcription/lagrangian_hessian.py): an SQP step inside GuSTO's trust region.

    ``fd_step``: the step of the central differences of the Jacobians that give the dynamics'
    second derivatives where the system has no closed form of them. ``form``: "reduced", the
    curvature on the controls alone, reduced by the hard dynamics rows
    (transcription/condensed_curvature.py), or "finsler", on every interval with a weight on the
    hard rows (transcription/lagrangian_hessian.py)."""

    fd_step: float = 1e-6
    form: str = "reduced"

    def __post_init__(self) -> None:
        _numbers("parameters.second_order", self, ("fd_step",))
        finite_positive("parameters.second_order.fd_step", self.fd_step)
        if self.form not in SECOND_ORDER_FORMS:
            raise ValueError(f"parameters.second_order.form must be one of {SECOND_ORDER_FORMS}, got {self.form!r}")


@dataclass
class EscpParameters:
    """Every setting of a solve, grouped by what it configures; change one with
    ``dataclasses.replace``, e.g. ``replace(p, gusto=replace(p.gusto, max_iterations=20))``.

    Args:
        gusto: GuSTO's own settings (:class:`GustoParameters`).
        convex: the LEOCPs' convex solver (:class:`ConvexSolverParameters`).
        coarse_start: the coarse start (:class:`CoarseStartParameters`), or None to start from
            the problem's guess.
        finishes: the finishes tried after accepted iterations, in this order (each a
            :class:`FinishParameters`: ``NewtonParameters``, ``ShootingParameters``); ``()`` is
            GuSTO alone.
        time_limit: wall-time budget of the whole solve in seconds (the coarse start's included), or None.
        verbose: print a line per iteration.
        second_order: the LEOCP's second-order term (:class:`SecondOrderParameters`), or None for
            the paper's first-order LEOCP.
        rollout: each LEOCP answer also rolled out through the nonlinear dynamics under its linear
            model's feedback, the rollout kept where its merit is lower (scp/rollout.py).
    """

    gusto: GustoParameters = field(default_factory=GustoParameters)
    convex: ConvexSolverParameters = field(default_factory=ConvexSolverParameters)
    coarse_start: Optional[CoarseStartParameters] = field(default_factory=CoarseStartParameters)
    finishes: tuple = field(default_factory=_default_finishes)
    time_limit: Optional[float] = None
    verbose: bool = False
    second_order: Optional[SecondOrderParameters] = None
    rollout: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.rollout, bool):
            raise ValueError(f"parameters.rollout must be True or False, got {self.rollout!r}")
        if self.second_order is not None and not isinstance(self.second_order, SecondOrderParameters):
            raise ValueError(
                f"parameters.second_order must be SecondOrderParameters or None, got {type(self.second_order).__name__}"
            )
        for name, kind in (("gusto", GustoParameters), ("convex", ConvexSolverParameters)):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"parameters.{name} must be {kind.__name__}, got {type(getattr(self, name)).__name__}")
        if self.coarse_start is not None and not isinstance(self.coarse_start, CoarseStartParameters):
            raise ValueError(
                f"parameters.coarse_start must be CoarseStartParameters or None, got {type(self.coarse_start).__name__}"
            )
        if not isinstance(self.finishes, (tuple, list)):
            raise ValueError(
                f"parameters.finishes must be a tuple of finish parameters (e.g. (NewtonParameters(),)), "
                f"got {type(self.finishes).__name__}"
            )
        self.finishes = tuple(self.finishes)
        for i, fin in enumerate(self.finishes):
            if not isinstance(fin, FinishParameters):
                raise ValueError(
                    f"parameters.finishes[{i}] must be finish parameters (NewtonParameters, ShootingParameters, "
                    f"or a FinishParameters of your own), got {type(fin).__name__}"
                )
        _numbers("parameters", self, (), ("time_limit",))
        if self.time_limit is not None and (not np.isfinite(self.time_limit) or self.time_limit <= 0):
            raise ValueError(f"parameters.time_limit must be > 0 seconds or None, got {self.time_limit!r}")
        _flag("parameters", self, "verbose")

    def finish(self, kind: type) -> Optional[FinishParameters]:
        """The first of ``finishes`` of type ``kind`` (e.g. ``NewtonParameters``), or None."""
        return next((f for f in self.finishes if isinstance(f, kind)), None)
