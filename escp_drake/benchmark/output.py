"""What every benchmark method returns, in the embedded coordinates of the instance."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class MethodOutput:
    status: str
    converged: bool
    iterations: int  # -1 where the method has no SCP iterations (an NLP solver)
    times: np.ndarray
    states: np.ndarray  # (K, N), embedded
    controls: np.ndarray  # (K-1, m)
    solve_time: float
    dynamics_error: float  # residual of the method's own discrete dynamics
    message: str = ""
