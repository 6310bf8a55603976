"""The discretisations a Problem may name, and its substeps per interval.

``SCHEMES``: the implicit midpoint rule, the trapezoidal rule with the control held, and the
two-stage Gauss-Legendre step (their residuals and linearisations: transcription/discretization.py).
Substeps, s > 1, carry each interval by s Gauss steps of h/s with its control held; they are
"gauss2" only, since its steps keep the quadratic invariants whatever their number.
"""

from __future__ import annotations

import numpy as np

SCHEMES = ("midpoint", "trapezoidal", "gauss2")
MAX_SUBSTEPS = 64  # past this, more knots cost less than more substeps per interval


def check_substeps(scheme: str, substeps) -> int:
    """``substeps`` as an int >= 1, or a ValueError naming the field; more than one needs "gauss2"."""
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ValueError(f"problem.substeps must be an integer >= 1, got {substeps!r}")
    if substeps > MAX_SUBSTEPS:
        raise ValueError(f"problem.substeps must be at most {MAX_SUBSTEPS}, got {substeps!r} (more knots instead)")
    if substeps > 1 and scheme != "gauss2":
        raise ValueError(f"problem.substeps = {substeps} needs discretization 'gauss2', got {scheme!r}")
    return int(substeps)
