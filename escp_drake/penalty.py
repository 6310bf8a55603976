"""Penalised state constraints: the term G_b of the cost, sum_j max(0, g_j(x)).

The paper (ref:Cost) keeps state constraints such as obstacle avoidance out of the hard
constraints: G = G_a + omega G_b, with G_b a penalty that is zero where the constraints
hold. In the LEOCP each row is linearised at the previous iterate and its hinge is written
with a slack, s >= 0, s >= g(x_k) + dg/dx (x - x_k), at cost omega * w * s (w the knot's
quadrature weight): an exact l1 penalty, so constraints that can be met are met exactly
once omega is large enough.

Anything with ``num_rows`` and ``evaluate`` is a penalty; obstacles (SceneGraph signed
distances) implement the same interface with g = margin - signed distance.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol, runtime_checkable

import numpy as np

from .autodiff import jacobian_x


@runtime_checkable
class StateConstraintPenalty(Protocol):
    """g(x) <= 0 at every knot, penalised by omega * sum max(0, g)."""

    name: str
    num_rows: int

    def evaluate(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Values g (K, num_rows) and Jacobians dg/dx (K, num_rows, N) at the knots X (K, N).

        Unused rows (e.g. obstacle pairs beyond a cut-off) may be returned as a very negative
        value with a zero gradient: their hinge stays inactive.

        A penalty may also have ``evaluate_within(X, within)``, the same where any row whose
        value at knot k is below -within[k] may read as unused (within[k] >= 0). The SCP calls
        it with the depth its next LEOCP can use (GustoSolver._penalty_within); signed
        distances use it to query fewer pairs.
        """
        ...


@dataclass
class FunctionPenalty:
    """A penalty g(x) <= 0 from one function of a single state (float and AutoDiffXd).

    With ``between_knots = n``, the rows are also imposed at n states on the chord between each
    two knots (x_{k,s} = (1 - s) x_k + s x_{k+1}), so that an obstacle thinner than a step is not
    jumped over.
    """

    function: Callable[[np.ndarray], np.ndarray]
    num_rows: int
    name: str = "penalty"
    between_knots: int = 0  # > 0: also at that many states between each two knots (escp_drake/between_knots.py)
    violation_slack: float = 0.0  # how far a row may exceed 0 before the constraint itself fails (a margin built in)

    def evaluate(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        K, N = X.shape
        G = np.empty((K, self.num_rows))
        J = np.empty((K, self.num_rows, N))
        for k in range(K):
            g, dg = jacobian_x(self.function, X[k], f"penalty {self.name!r}")
            if g.size != self.num_rows:
                raise ValueError(f"penalty {self.name!r} returned {g.size} rows, declared num_rows = {self.num_rows}")
            G[k], J[k] = g, dg
        return G, J


def hinge_total(G: np.ndarray, weights: np.ndarray) -> float:
    """sum_k w_k sum_j max(0, g_kj): the discretised integral of G_b."""
    return float(weights @ np.maximum(G, 0.0).sum(axis=1))


@dataclass
class LinearPenalty:
    """Rows g(x) = A x - b <= 0, the same at every knot (e.g. joint limits on a circle)."""

    A: np.ndarray
    b: np.ndarray
    name: str = "linear penalty"

    def __post_init__(self) -> None:
        self.A = np.atleast_2d(np.asarray(self.A, dtype=float))
        self.b = np.asarray(self.b, dtype=float).reshape(-1)
        if self.b.shape != (self.A.shape[0],) or not (np.isfinite(self.A).all() and np.isfinite(self.b).all()):
            raise ValueError(f"penalty {self.name!r}: A {self.A.shape} and b {self.b.shape} must be finite and agree")

    @property
    def num_rows(self) -> int:
        return self.A.shape[0]

    def evaluate(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return X @ self.A.T - self.b, np.broadcast_to(self.A, (X.shape[0],) + self.A.shape)
