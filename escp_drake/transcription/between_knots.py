"""Penalised rows between the knots: a state penalty evaluated at sub-knot states.

A trajectory whose knots keep every penalised row can still cross a thin obstacle between two
knots (an arm link through a 2 cm shelf board). A penalty that declares ``between_knots = n``
(``SignedDistancePenalty`` does, with n = 1) gets, on each interval [t_k, t_{k+1}], the rows of
its own evaluation at the n sub-knot states

    x_{k,s} = (1 - s) x_k + s x_{k+1},     s = 1/(n+1), ..., n/(n+1),

so that its rows hold on a grid n + 1 times finer than the knots. A stationary answer is then
checked on a grid of 8 points per interval (twice the Simulator's validation); where a row
fails there, the SCP goes on from it with n raised to 2n + 1 (EscpSolver._refined), and reports
UNSAFE if that fails too. A row g(x_{k,s}) reads two knots, and its gradient is the convex
combination of TrajOpt's swept-volume rows:

    d g / d x_k = (1 - s) grad g(x_{k,s}),     d g / d x_{k+1} = s grad g(x_{k,s}),
    d^2 g / d(x_k, x_{k+1})^2 = [[(1-s)^2, s(1-s)], [s(1-s), s^2]] (x) grad^2 g(x_{k,s}).

The chord is the straight line in the embedding. Mapped to the plant's positions (q_i = atan2
for a joint on a circle) it runs along the joint's arc between the two knots; its spacing along
the arc differs from the held control's by O(dq^3), which the penalty's margin covers; the
check of a stationary answer is on the same chords, and the Simulator's validation on the
held-control trajectory itself. Interval k's rows carry the weight h_k in the penalty integral.
"""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from ..model.penalty import as_penalty


def sample_fractions(n: int) -> np.ndarray:
    """The n interior fractions s = i / (n + 1), i = 1..n, of an interval."""
    return np.arange(1, n + 1) / (n + 1.0)


def interpolate(X: np.ndarray, s: float) -> np.ndarray:
    """x_{k,s} = (1 - s) x_k + s x_{k+1} for every interval, (K-1, N)."""
    return (1.0 - s) * X[:-1] + s * X[1:]


def declared_samples(penalty) -> int:
    """How many sub-knot samples per interval ``penalty`` asks for (0 when it declares none)."""
    n = getattr(penalty, "between_knots", 0)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(
            f"penalty {getattr(penalty, 'name', penalty)!r}: between_knots must be an integer >= 0, got {n!r}"
        )
    return int(n)


class IntervalRows:
    """The between-knot rows of a list of penalties, (K-1, Q) with Q = sum_i n_i P_i.

    Column layout: penalty i's block, sample a within it, then the penalty's own row j.
    A row's value reads the pair (x_k, x_{k+1}); its Jacobian is over those 2N coordinates.
    """

    def __init__(self, penalties: Sequence, state_dim: int):
        self.penalties = [as_penalty(p) for p in penalties]
        self.N = state_dim
        self.blocks: list[tuple[int, np.ndarray, int, int]] = []  # (penalty index, fractions, P_i, first column)
        col = 0
        for i, pen in enumerate(self.penalties):
            n = declared_samples(pen)
            if n:
                P = int(pen.num_rows)
                self.blocks.append((i, sample_fractions(n), P, col))
                col += n * P
        self.num_rows = col

    def __bool__(self) -> bool:
        return self.num_rows > 0

    def fraction(self, pen_index: int, sample: int) -> float:
        for i, s, _, _ in self.blocks:
            if i == pen_index:
                return float(s[sample])
        raise KeyError(pen_index)

    @staticmethod
    def _interval_within(within: Optional[np.ndarray], K: int) -> Optional[np.ndarray]:
        if within is None:
            return None
        w = np.broadcast_to(np.asarray(within, dtype=float), (K,))
        return np.maximum(w[:-1], w[1:])

    def _stacked(self, X: np.ndarray, s: np.ndarray) -> np.ndarray:
        """The sub-knot states of every interval and fraction, interval-major: ((K-1) n, N)."""
        return ((1.0 - s)[None, :, None] * X[:-1, None, :] + s[None, :, None] * X[1:, None, :]).reshape(-1, X.shape[1])

    def evaluate(
        self, X: np.ndarray, within: Optional[np.ndarray] = None, with_gradient: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """Values (K-1, Q) and Jacobians (K-1, Q, 2N) over (x_k, x_{k+1}). ``within`` (per knot) lets
        a penalty leave out rows deeper than that below their kink, as for the knots' rows."""
        K, N = X.shape
        G = np.full((K - 1, self.num_rows), -1.0)
        J = np.zeros((K - 1, self.num_rows, 2 * N))
        wi = self._interval_within(within, K)
        for i, s, P, col in self.blocks:
            pen, n = self.penalties[i], s.size
            Xs = self._stacked(X, s)
            ws = None if wi is None else np.repeat(wi, n)
            g, dg = pen.evaluate(Xs) if ws is None else pen.evaluate_within(Xs, ws)
            g = g.reshape(K - 1, n * P)
            G[:, col : col + n * P] = g
            if with_gradient:
                dg = dg.reshape(K - 1, n * P, N)
                a = np.repeat(1.0 - s, P)[None, :, None]
                b = np.repeat(s, P)[None, :, None]
                J[:, col : col + n * P, :N] = a * dg
                J[:, col : col + n * P, N:] = b * dg
        return G, J

    def labelled(self, X: np.ndarray, within: Optional[np.ndarray] = None) -> tuple[np.ndarray, list]:
        """Values (K-1, Q) and each row's label per interval: (penalty index, sample index, the
        penalty's own label of the row), None for an unused row (see finish/newton/)."""
        K, N = X.shape
        G = np.full((K - 1, self.num_rows), -1.0)
        labels = [[None] * self.num_rows for _ in range(K - 1)]
        wi = self._interval_within(within, K)
        for i, s, P, col in self.blocks:
            pen, n = self.penalties[i], s.size
            Xs = self._stacked(X, s)
            ws = np.full(Xs.shape[0], np.inf) if wi is None else np.repeat(wi, n)
            g, _, lab = pen.evaluate_labelled(Xs, None if wi is None else ws, with_gradient=False)
            G[:, col : col + n * P] = g.reshape(K - 1, n * P)
            for k in range(K - 1):
                for a in range(n):
                    for j, label in enumerate(lab[k * n + a]):
                        labels[k][col + a * P + j] = None if label is None else (i, a, label)
        return G, labels

    def max_violation(self, X: np.ndarray, samples: int, slack: Sequence[float]) -> tuple[float, int, float]:
        """The largest g - slack_i over ``samples`` interior points of every interval (a finer grid
        than the rows', to check them), with the interval and fraction where it occurs."""
        s = sample_fractions(samples)
        worst, where, frac = -np.inf, -1, 0.0
        for i, _, P, _ in self.blocks:
            pen = self.penalties[i]
            Xs = self._stacked(X, s)
            # only rows near their kink can be violated: deeper ones may read as unused; and the
            # check reads values only (a signed distance's gradient is most of its query)
            ws = np.full(Xs.shape[0], 2.0 * max(float(slack[i]), 1e-3))
            g = pen.evaluate_labelled(Xs, ws, with_gradient=False)[0]
            v = np.max(g, axis=1) - float(slack[i])
            r = int(np.argmax(v))
            if v[r] > worst:
                worst, where, frac = float(v[r]), r // samples, float(s[r % samples])
        return worst, where, frac
