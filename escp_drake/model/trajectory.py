"""A discrete trajectory, as the validation and a solver's peers exchange it.

The knot times t_0..t_{K-1}, the states x_k at them (K, N), the controls u_k (K-1, m), u_k held
over [t_k, t_{k+1}) (or, for a method whose hold is first-order, the knot values it interpolates),
and the cost the method claims for it. Any solver's answer is one, whatever made it: E-SCP's
``ScpResult.trajectory()``, a peer's output, a trajectory read from a file.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np


@dataclass(frozen=True)
class Trajectory:
    """Knot times (K,), states (K, N), controls (K-1, m) held, or (K, m) for a first-order hold, and
    the claimed cost (None: not claimed; the validation then takes the discrete cost of the
    problem at it, for held controls)."""

    times: np.ndarray
    states: np.ndarray
    controls: np.ndarray
    cost: Optional[float] = None

    def __post_init__(self) -> None:
        times, states, controls = (np.asarray(a, dtype=float) for a in (self.times, self.states, self.controls))
        if times.ndim != 1 or states.ndim != 2 or controls.ndim != 2:
            raise ValueError(
                f"trajectory: times (K,), states (K, N) and controls (K-1, m) expected, got shapes "
                f"{times.shape}, {states.shape}, {controls.shape}"
            )
        # held controls are K-1; a first-order hold's knot values are K
        if states.shape[0] != times.size or controls.shape[0] not in (times.size - 1, times.size):
            raise ValueError(
                f"trajectory: {times.size} times need {times.size} states and {times.size - 1} controls "
                f"({times.size} for a first-order hold), got {states.shape[0]} and {controls.shape[0]}"
            )
        finite = np.isfinite(times)
        if finite.all() and times.size > 1 and not np.all(np.diff(times) > 0):
            k = int(np.flatnonzero(np.diff(times) <= 0)[0])
            raise ValueError(
                f"trajectory.times must increase: times[{k}] = {times[k]} and times[{k + 1}] = {times[k + 1]}"
            )
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "states", states)
        object.__setattr__(self, "controls", controls)


def as_trajectory(answer) -> Trajectory:
    """``answer`` as a :class:`Trajectory`: itself, or anything with ``times``, ``states``,
    ``controls`` (and optionally ``cost``) such as an ``ScpResult``."""
    if isinstance(answer, Trajectory):
        return answer
    try:
        return Trajectory(answer.times, answer.states, answer.controls, getattr(answer, "cost", None))
    except AttributeError:
        raise ValueError(f"a trajectory (times, states, controls) expected, got {type(answer).__name__}") from None
