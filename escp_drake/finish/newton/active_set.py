"""The active set of a KKT Newton attempt: the contact candidates held under complementarity, and
the active bounds and balls of U held as equalities; and the LEOCP's contact set, which says
when the SCP's contacts have settled (NewtonParameters.settled)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Optional

import numpy as np


@dataclass
class ActiveSet:
    candidates: (
        list  # (k, (i, label)): penalised row of penalty i at knot k (or between k and k+1), under complementarity
    )
    box: list  # (k, i, bound): u_ki = bound
    balls: list  # (k, b): ||u_k[ball b]|| = r_b


class Between(NamedTuple):
    """The label of a row between the knots: sample ``sample`` of its interval, and the penalty's
    own label of the row there. A candidate (k, (i, Between(a, label))) is the row of penalty i
    at x_{k,s} = (1 - s) x_k + s x_{k+1} (escp_drake/transcription/between_knots.py)."""

    sample: int
    label: object


def is_between(label) -> bool:
    return isinstance(label[1], Between)


def contact_set(
    penalties, omega: float, weights: np.ndarray, tolerance: float, interval_weights: Optional[np.ndarray] = None
) -> frozenset:
    """The hinge rows (k, j) whose LEOCP multiplier (``penalties`` (K, P), as ``Duals.penalties``)
    exceeds ``tolerance * omega * w_k``; with ``penalties`` a pair (knots' (K, P), intervals' (K-1, Q),
    as ``Duals.intervals``), also the rows between the knots, as (k, j, "interval") with weights
    ``interval_weights`` (h_k)."""
    intervals = None
    if isinstance(penalties, tuple):
        penalties, intervals = penalties
    out = set()
    if penalties is not None and penalties.size:
        out |= {(int(k), int(j)) for k, j in zip(*np.nonzero(penalties > tolerance * omega * weights[:, None]))}
    if intervals is not None and intervals.size:
        out |= {
            (int(k), int(j), "interval")
            for k, j in zip(*np.nonzero(intervals > tolerance * omega * interval_weights[:, None]))
        }
    return frozenset(out)
