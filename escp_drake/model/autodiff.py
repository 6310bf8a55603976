"""Jacobians from Drake's forward-mode autodiff (``AutoDiffXd``).

The user writes one function; it is evaluated on floats for values and on AutoDiffXd
arrays seeded with the identity for Jacobians, so no derivative is written by hand.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from pydrake.autodiffutils import AutoDiffXd, InitializeAutoDiff


def _value_and_gradient(y, n: int, name: str) -> tuple[np.ndarray, np.ndarray]:
    arr = np.asarray(y, dtype=object)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise ValueError(f"{name} must return a 1-D array, got shape {arr.shape}")
    val = np.empty(arr.size)
    J = np.zeros((arr.size, n))
    for i, yi in enumerate(arr):
        if isinstance(yi, AutoDiffXd):
            val[i] = yi.value()
            d = yi.derivatives()
            if d.size == n:  # an entry that lost its derivatives is a constant
                J[i] = d
        else:
            val[i] = float(yi)
    return val, J


def jacobian_xu(
    fun: Callable, x: np.ndarray, u: np.ndarray, name: str = "dynamics"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Value f(x, u) and the Jacobians (df/dx, df/du) at one point, by AutoDiffXd."""
    n, m = x.shape[0], u.shape[0]
    seed = InitializeAutoDiff(np.concatenate([x, u])).reshape(-1)
    val, J = _value_and_gradient(fun(seed[:n], seed[n:]), n + m, name)
    return val, J[:, :n], J[:, n:]


def jacobian_x(fun: Callable, x: np.ndarray, name: str = "function") -> tuple[np.ndarray, np.ndarray]:
    """Value g(x) and dg/dx at one point, by AutoDiffXd."""
    x = np.asarray(x, dtype=float)
    seed = InitializeAutoDiff(x).reshape(-1)
    return _value_and_gradient(fun(seed), x.shape[0], name)
