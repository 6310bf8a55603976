"""The Lagrange multipliers of a solved LEOCP, as Drake reports them, in the knots' shapes.

They belong to the transcription (the LEOCP's rows); the SCP's result carries the last ones, and
the finishes start from them (the KKT Newton finish's multipliers, the shooting method's costate).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Duals:
    """Lagrange multipliers of the last solved LEOCP, as Drake reports them.

    Convention (Drake's ``GetDualSolution``, checked by finite differences in the tests): the
    dual of an equality row a'z = b is the sensitivity dJ*/db of the optimal LEOCP cost.

    - ``dynamics[k]`` (K-1, N): rows written as linearised r_k = 0, where a perturbation eps of
      the right-hand side means x_{k+1} - x_k - h F(...) = eps. In the continuous limit
      -dynamics[k] is the PMP costate p(t_{k+1/2}) (escp_drake/finish/shooting.py).
    - ``initial`` (N,): of x_0 = x0, i.e. dJ*/dx0.
    - ``constraints[i]``: of G^i linearised = 0 (a perturbation of -G^i(x_k)).
    - ``penalties`` (K, P): the multipliers lambda_kj >= 0 of the hinge rows
      S_kj >= g_j(x_k) (linearised), i.e. minus Drake's dual; lambda_kj lies in
      [0, omega w_k], strictly inside on a contact (g_j = 0), and the penalty's share of the
      costate jump at knot k is sum_j lambda_kj grad g_j.
    - ``intervals`` (K-1, Q): likewise for the rows between the knots (escp_drake/transcription/between_knots.py),
      lambda in [0, omega h_k].
    """

    dynamics: np.ndarray
    initial: np.ndarray
    constraints: list[np.ndarray]
    penalties: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    intervals: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
