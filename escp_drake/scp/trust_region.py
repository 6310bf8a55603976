"""GuSTO's acceptance ratio and its trust-region and penalty-weight updates.

The ratio of the authors' code: the error of the linearisation at the candidate, relative to
the size of the linearised quantities,

    rho = (sum_k ||r_k(x, u)|| + sum_k |G_b(x_k) - G_b,lin(x_k)|) / (sum_k ||x_{k+1} - x_k|| + sum_k G_b,lin(x_k)),

where r_k is the nonlinear discrete dynamics residual (its linearisation is zero at the
candidate, since the LEOCP holds it hard) and G_b(x_k) = sum_j max(0, g_j(x_k)) the hinge sum
of the penalised rows at knot k. A bilinear
model error is second order in the step, so rho shrinks with Delta: the test of
"did the model predict the truth" that an actual/predicted cost ratio asks is replaced by
"is the model still valid here", which does not crawl when the cost barely changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .parameters import GustoParameters


def acceptance_ratio(
    dyn_residual: np.ndarray,
    X_new: np.ndarray,
    pen_new: np.ndarray,
    pen_lin: np.ndarray,
) -> float:
    num = float(np.linalg.norm(dyn_residual, axis=1).sum())
    den = float(np.linalg.norm(np.diff(X_new, axis=0), axis=1).sum())
    if pen_new.size:
        # Compared knot by knot through the hinge sums G_b(x_k): only active rows matter to the
        # cost, and a row may stand for another pair (say, another obstacle) at the candidate.
        gb_new = np.maximum(pen_new, 0.0).sum(axis=1)
        gb_lin = np.maximum(pen_lin, 0.0).sum(axis=1)
        num += float(np.abs(gb_new - gb_lin).sum())
        den += float(gb_lin.sum())
    if den <= 0.0:
        return 0.0 if num <= 0.0 else np.inf
    return num / den


@dataclass
class TrustRegionState:
    """Delta, omega and the trust-region penalty weight, and the decision on one candidate.

    The penalty trust region has a weight of its own (``tr_weight``, starting at omega0):
    with one omega for both hinges, an obstacle that the linearisation says needs a step
    longer than Delta keeps both violated at every omega, and omega runs to omega_max.
    """

    delta: float
    omega: float
    tr_weight: float

    def decide(
        self,
        params: GustoParameters,
        rho: float,
        trust_region_violated: bool,
        constraints_violated: bool,
        cycling: bool = False,
        step_sq: float = np.inf,
    ) -> tuple[bool, str]:
        """Accept or reject a candidate and update (Delta, omega, omega_tr); returns (accepted, note).

        rho decides acceptance. A rejected candidate that also left the penalty trust region
        raises its weight: rejecting every such candidate outright (GuSTO's rule) loops
        forever when the hard goal rows cannot be reached from inside the region.
        """
        if rho > params.rho1 or cycling:
            # shrink from the step actually taken (max_k ||x_k - x_k^-||^2): shrinking a Delta
            # that did not bind returns the same candidate, and the rejection is repeated
            ball = params.trust_region != "quadratic"  # there Delta is a weight, not a radius
            self.delta = params.beta_fail * (min(self.delta, step_sq) if ball else self.delta)
            note = (
                f"rho {rho:.3g} > rho1: Delta shrunk"
                if rho > params.rho1
                else "back to the previous iterate: Delta shrunk"
            )
            if trust_region_violated:
                # capped: past omega_max the subproblem only gets ill-conditioned
                self.tr_weight = min(self.tr_weight * params.gamma_fail, params.omega_max)
                note += ", trust-region weight raised"
            return False, note
        note = "accepted"
        # grow only a region that held the step back: a step inside it says nothing of a larger one
        held_back = params.trust_region == "quadratic" or step_sq >= 0.25 * self.delta
        if rho < params.rho0 and not trust_region_violated and held_back:
            self.delta = min(params.beta_succ * self.delta, params.delta0)

        if constraints_violated:
            self.omega *= params.gamma_fail
            note += ", linearised penalised rows violated: omega raised"
        return True, note
