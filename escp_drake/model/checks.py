"""Checks of parameter fields, each raising ValueError that names the field and the value."""

from __future__ import annotations

import numpy as np


def integer_at_least(field: str, value, minimum: int) -> None:
    """``value`` must be an integer (not a bool) >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        what = "a positive integer" if minimum == 1 else f"an integer >= {minimum}"
        raise ValueError(f"{field} must be {what}, got {value!r}")


def finite_positive(field: str, value) -> None:
    """``value`` must be a finite number (not a bool) > 0."""
    if isinstance(value, bool) or not (
        isinstance(value, (int, float, np.floating, np.integer)) and np.isfinite(value) and value > 0
    ):
        raise ValueError(f"{field} must be finite and > 0, got {value!r}")
