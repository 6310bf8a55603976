"""Penalised state constraints: the term G_b of the cost, sum_j max(0, g_j(x)).

The paper (ref:Cost) keeps state constraints such as obstacle avoidance out of the hard
constraints: G = G_a + omega G_b, with G_b a penalty that is zero where the constraints
hold. In the LEOCP each row is linearised at the previous iterate and its hinge is written
with a slack, s >= 0, s >= g(x_k) + dg/dx (x - x_k), at cost omega * w * s (w the knot's
quadrature weight): an exact l1 penalty, so constraints that can be met are met exactly
once omega is large enough.

Anything with ``num_rows`` and ``evaluate`` is a penalty (:class:`StateConstraintPenalty`).
:class:`PenaltyBase` declares the optional capabilities the solver can use, each with a default
that is exact but slower; a penalty without the base class gets those defaults through
:func:`as_penalty`. Obstacles (SceneGraph signed distances, escp_drake/robots/collision.py) implement
them all, with g = margin - signed distance.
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
        it with the depth its next LEOCP can use (Gusto._penalty_within); signed
        distances use it to query fewer pairs.
        """
        ...


class PenaltyBase:
    """The optional capabilities of a penalty, and their defaults.

    - ``between_knots``: rows also at that many states on the chord of each interval
      (escp_drake/transcription/between_knots.py);
    - ``violation_slack``: how far a row may exceed 0 before the constraint itself fails (a
      margin built into the rows), for the check between the knots;
    - ``evaluate_within(X, within)``: ``evaluate`` where rows deeper than within[k] below their
      kink may read as unused (default: every row);
    - ``evaluate_labelled(X, within, with_gradient)``: also each row's label per state, the same
      label for the same constraint whatever its row (default: the row's index); the KKT Newton
      finish follows its contacts by label;
    - ``evaluate_pairs(X, labels)``: the rows of the given labels, one per state, without a
      broad phase (``has_pair_queries``);
    - ``pair_hessians(X, labels, eps)``: their second derivatives (``has_pair_hessians``), used
      by the KKT Newton finish where ``pair_hessians_cheaper(coordinates)`` says they cost less than
      differences of the gradients of ``rows_by_label`` in the ``coordinates`` state coordinates
      the rows read (the default: never);
    - ``positions_jacobian``: the map's Jacobian to the plant's positions, whose non-zero
      columns are the state coordinates the rows can depend on (None: all of them).
    """

    between_knots: int = 0
    violation_slack: float = 0.0
    has_pair_queries: bool = False
    has_pair_hessians: bool = False
    positions_jacobian = None

    def evaluate_within(self, X: np.ndarray, within: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.evaluate(X)

    def evaluate_labelled(
        self, X: np.ndarray, within=None, with_gradient: bool = True
    ) -> tuple[np.ndarray, np.ndarray, list]:
        G, J = self.evaluate(X) if within is None else self.evaluate_within(X, within)
        return G, J, [list(range(G.shape[1]))] * X.shape[0]

    def evaluate_pairs(self, X: np.ndarray, labels: list) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError(f"penalty {self.name!r} has no pair queries")

    def pair_hessians(self, X: np.ndarray, labels: list, eps: float) -> np.ndarray:
        raise NotImplementedError(f"penalty {self.name!r} has no pair Hessians")

    def pair_hessians_cheaper(self, coordinates: int) -> bool:
        return False


class _Defaults(PenaltyBase):
    """A penalty with only ``num_rows`` and ``evaluate``, given the defaults of PenaltyBase."""

    def __init__(self, penalty):
        self._penalty = penalty
        self.name = getattr(penalty, "name", "penalty")
        self.num_rows = penalty.num_rows
        self.between_knots = getattr(penalty, "between_knots", 0)
        self.violation_slack = getattr(penalty, "violation_slack", 0.0)

    def evaluate(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._penalty.evaluate(X)


def as_penalty(penalty) -> PenaltyBase:
    """``penalty`` with every capability of PenaltyBase (its own, or the defaults)."""
    return penalty if isinstance(penalty, PenaltyBase) else _Defaults(penalty)


def rows_by_label(
    penalty: PenaltyBase, pen_index: int, states: np.ndarray, labels: list
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(values, gradients (n, N), found) of the row labelled ``labels[i]`` = (pen_index, label) at
    each ``states[i]``: one pair query each where the penalty has them, else a labelled
    evaluation, in which a row that has gone (beyond a cut-off) is not found (value -1, gradient 0)."""
    pen, n = as_penalty(penalty), states.shape[0]
    if pen.has_pair_queries:  # one pair per query: no broad phase, no sort
        g, J = pen.evaluate_pairs(states, [label[1] for label in labels])
        return g, J, np.ones(n, dtype=bool)
    G, J, L = pen.evaluate_labelled(states)
    L = [[None if a is None else (pen_index, a) for a in row] for row in L]
    g, Jo, found = np.full(n, -1.0), np.zeros((n, states.shape[1])), np.zeros(n, dtype=bool)
    for r in range(n):
        if labels[r] in L[r]:
            c = L[r].index(labels[r])
            g[r], Jo[r], found[r] = G[r, c], J[r, c], True
    return g, Jo, found


@dataclass
class FunctionPenalty(PenaltyBase):
    """A penalty g(x) <= 0 from one function of a single state (float and AutoDiffXd).

    With ``between_knots = n``, the rows are also imposed at n states on the chord between each
    two knots (x_{k,s} = (1 - s) x_k + s x_{k+1}), so that an obstacle thinner than a step is not
    jumped over.
    """

    function: Callable[[np.ndarray], np.ndarray]
    num_rows: int
    name: str = "penalty"
    between_knots: int = 0  # > 0: also at that many states between each two knots (transcription/between_knots.py)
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
class LinearPenalty(PenaltyBase):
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
