"""All parameters of the SCP procedure (GuSTO) in one object, with the defaults chosen here.

Meaning (GuSTO, Bonalli et al. 2019, as run by the E-SCP paper):

- trust region, per knot, in squared state units (``trust_region``):
  ``"penalty"`` (default, the paper's ref:Cost_k): omega_tr * h(||x - x_k||^2 - Delta) with
  h(s) = max(0, s), written exactly with a slack and a rotated Lorentz cone (conic solver);
  ``"hard"``: ||x - x_k||^2 <= Delta; ``"quadratic"``: (w_k / Delta) ||x - x_k||^2, a
  proximal term, so the LEOCP is a QP that OSQP can solve; there Delta is a weight, not a
  radius, and delta0 = 10 suits unit-scale costs (0.5 makes it crawl). 0 < Delta <= delta0.
- acceptance ratio rho = (sum of |nonlinear - linearised| over the dynamics residuals and
  the knots' hinge sums G_b) / (sum of |linearised|), as in the authors' code (trust_region.py).
  rho > rho1 rejects the candidate and sets Delta = beta_fail * min(Delta, max_k ||x_k - x_k^-||^2)
  (from the step taken: shrinking a Delta that did not bind gives the same candidate back),
  and raises omega_tr by gamma_fail if the candidate also left the penalty trust region.
  rho < rho0 accepts it and grows Delta by beta_succ up to delta0, if the region held the
  step back (max_k ||x_k - x_k^-||^2 >= Delta / 4); in between, accepts it. A candidate that
  lands next to the iterate before the current one with a step as long as the last is a
  cycle, and is rejected like rho > rho1 (GuSTO's rule alone let the arm cycle). An accepted
  candidate whose LEOCP slacks are non-zero while the trust region did not bind (omega too
  weak, not the region) raises omega by gamma_fail, and so does a stationary point that
  violates the rows.
- termination (Corollary 1): omega > omega_max -> only soft constraints hold; a relative
  step max|x - x_k| / max(1, max|x_k|) (and likewise for u) below step_tolerance ->
  stationary point; max_iterations or time_limit.
- the KKT Newton finish (on by default, ``newton=NewtonParameters()``; ``None`` is GuSTO
  alone): once the step is small and the LEOCP's contact set has settled, Newton's method on
  the discrete problem's KKT conditions finishes the solve (escp_drake/finish/kkt_newton.py); GuSTO's
  own tail is linear (0.77 per iteration on the arm, 46-52 iterations to a step of 1e-6).
- shooting (Section IV, off by default): with ``shooting=ShootingParameters()``, after an
  accepted iteration whose relative step is at most ``shooting.trigger_step``, a shooting
  method warm-started from the duals tries to finish the solve (escp_drake/finish/shooting.py);
  use it with ``newton=None``, or the Newton finish, tried first, usually ends the solve.
  The result's ``finished_by`` says which one finished.
- virtual controls (``virtual_control``, on): when a hard LEOCP fails (its linearisation
  about a poor iterate infeasible), the dynamics and pointwise rows get l1-penalised slacks at
  ``virtual_weight * omega`` per unit (leocp.py, elastic mode), so that the SCP moves on; the
  slacks leave the program again after the first accepted step whose slack is at most
  ``slack_tolerance``, and a stationary point with slack raises omega, so a converged answer
  has the dynamics hard (no slack variable in its rows).
- the coarse start (on by default, ``coarse_start=CoarseStartParameters()``; ``None`` to
  start from the problem's guess): a problem of 50 knots or more is first solved on a grid of
  about 25, and the fine SCP starts from that trajectory (escp_drake/scp/coarse_start.py).

Defaults chosen by measurement (scripts/bench_iteration.py and the tests' problems: T^3 and
T^7 rest-to-rest, attitude slews, a point on S^2):
- delta0 = 0.5: median 10 iterations on T^7 against 14 for 10 (the authors' range 1..1000
  is for their scalings); rho1 = 0.3: 0.5 accepted a step that left the torus far enough
  (|x| ~ 0.1) to lose controllability, then the LEOCP went unbounded.
- "penalty" trust region: the ball-shaped regions took 4-5 iterations on the attitude slews
  where the quadratic one took 70-100 (its weight is relative to the cost's scale, which
  there is small); on T^7 "quadratic" solves 2.5x faster per iteration (8 ms, a QP) but
  took a median 81 iterations to the ball's 9. It is the one that converged on a unicycle
  (R^2 x S^1), where the ball-shaped regions cycled between two iterates.
- step_tolerance = 1e-6: the dynamics residual after a step of size s is O(s^2), so this
  leaves dynamics errors near 1e-14 and manifold errors near 1e-13 on T^7.
- loose_tolerance = 1e-6 while the last accepted relative step exceeds loose_step = 0.05 (from
  the first iteration): the LEOCP's answer there only sets the next linearisation point, and
  Clarabel takes fewer interior-point iterations; after, the solver's own tolerances (1e-11).
  Arm instances 0-39 with the coarse start: 5 % less time in all, the same iterations and costs;
  1e-4 was 4 % slower, and a tolerance graded with the step took more SCP iterations. None: the
  solver's tolerances throughout.
- Clarabel: about 16 ms per arm-sized LEOCP with the penalty rows and trust-region cones
  screened (leocp.py, penalty_rows.py; 54.6 ms with every row and cone), against 16-165 ms for
  Drake's OSQP (solvers.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Optional

import numpy as np

from ..model.checks import finite_positive, integer_at_least
from .coarse_start import CoarseStartParameters
from ..finish.kkt_newton import NewtonParameters
from ..finish.shooting import ShootingParameters

TRUST_REGIONS = ("penalty", "hard", "quadratic")


@dataclass
class GustoParameters:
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
    solver: str = "clarabel"
    solver_options: dict = field(default_factory=dict)
    loose_tolerance: Optional[float] = 1e-6
    loose_step: float = 0.05
    time_limit: Optional[float] = None
    verbose: bool = False
    newton: Optional[NewtonParameters] = field(default_factory=NewtonParameters)
    shooting: Optional[ShootingParameters] = None
    coarse_start: Optional[CoarseStartParameters] = field(default_factory=CoarseStartParameters)
    virtual_control: bool = True
    virtual_weight: float = 100.0
    slack_tolerance: float = 1e-8

    def __post_init__(self) -> None:
        # every number is a real number first (not a bool, not a string), so that each check below
        # compares numbers and a wrong type names its field
        numbers = (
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
            "loose_step",
            "virtual_weight",
            "slack_tolerance",
        )
        optional = ("loose_tolerance", "time_limit")
        for name in numbers + optional:
            v = getattr(self, name)
            if v is None and name in optional:
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise ValueError(
                    f"parameters.{name} must be a number{' or None' if name in optional else ''}, got {v!r}"
                )
        for name in ("verbose", "virtual_control"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"parameters.{name} must be True or False, got {getattr(self, name)!r}")
        if not isinstance(self.solver, str):
            raise ValueError(f"parameters.solver must be a solver name, got {self.solver!r}")
        for name in ("delta0", "omega0", "omega_max", "beta_succ", "gamma_fail", "step_tolerance"):
            finite_positive(f"parameters.{name}", getattr(self, name))
        for name in ("trust_region_tolerance", "constraint_tolerance"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"parameters.{name} must be finite and >= 0, got {v!r}")
        if not 0.0 <= self.rho0 <= self.rho1:
            raise ValueError(f"parameters.rho0 = {self.rho0} and rho1 = {self.rho1} must satisfy 0 <= rho0 <= rho1")
        if not 0.0 < self.beta_fail < 1.0:
            raise ValueError(f"parameters.beta_fail must be in (0, 1), got {self.beta_fail!r}")
        if self.beta_succ < 1.0 or self.gamma_fail <= 1.0:
            raise ValueError(
                f"parameters.beta_succ must be >= 1 and gamma_fail > 1, got {self.beta_succ!r}, {self.gamma_fail!r}"
            )
        if self.omega0 < 1.0 or self.omega0 > self.omega_max:
            raise ValueError(f"parameters.omega0 must be in [1, omega_max], got {self.omega0!r}")
        integer_at_least("parameters.max_iterations", self.max_iterations, 1)
        if not isinstance(self.virtual_control, bool):
            raise ValueError(f"parameters.virtual_control must be True or False, got {self.virtual_control!r}")
        finite_positive("parameters.virtual_weight", self.virtual_weight)
        finite_positive("parameters.slack_tolerance", self.slack_tolerance)
        if self.trust_region not in TRUST_REGIONS:
            raise ValueError(f"parameters.trust_region must be one of {TRUST_REGIONS}, got {self.trust_region!r}")
        if self.loose_tolerance is not None:
            finite_positive("parameters.loose_tolerance", self.loose_tolerance)
        finite_positive("parameters.loose_step", self.loose_step)
        if self.time_limit is not None and (not np.isfinite(self.time_limit) or self.time_limit <= 0):
            raise ValueError(f"parameters.time_limit must be > 0 seconds or None, got {self.time_limit!r}")
        if not isinstance(self.solver_options, dict):
            raise ValueError(f"parameters.solver_options must be a dict, got {type(self.solver_options).__name__}")
        if self.newton is not None and not isinstance(self.newton, NewtonParameters):
            raise ValueError(f"parameters.newton must be NewtonParameters or None, got {type(self.newton).__name__}")
        if self.shooting is not None and not isinstance(self.shooting, ShootingParameters):
            raise ValueError(
                f"parameters.shooting must be ShootingParameters or None, got {type(self.shooting).__name__}"
            )
        if self.coarse_start is not None and not isinstance(self.coarse_start, CoarseStartParameters):
            raise ValueError(
                f"parameters.coarse_start must be CoarseStartParameters or None, got {type(self.coarse_start).__name__}"
            )

    def replace(self, **changes) -> "GustoParameters":
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(changes)
        return GustoParameters(**values)
