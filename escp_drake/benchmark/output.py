"""What every benchmark method returns, in the embedded coordinates of the instance."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np


@dataclass
class MethodOutput:
    status: str
    converged: bool
    iterations: int  # -1 where the method has no SCP iterations (an NLP solver)
    times: np.ndarray
    states: np.ndarray  # (K, N), embedded
    controls: np.ndarray  # (K-1, m) held over each interval; (K, m) knot values when hold is "foh"
    solve_time: float
    dynamics_error: float  # residual of the method's own discrete dynamics
    message: str = ""
    finished_by: str = ""  # "scp" or "shooting" for the E-SCP methods
    dual_agreement: Optional[float] = None  # |p(0) from the duals - converged p(0)| / |p(0)| of an accepted shooting
    hold: str = "zoh"  # how the input is held between knots (model/cost.py): "zoh", or a collocation's "foh"
