"""The Fischer-Burmeister function: a contact's complementarity nu >= 0 >= g, nu g = 0 as one equation.

Used by the KKT Newton finish and by both shooters for the penalised rows that touch.
"""

from __future__ import annotations

import numpy as np


def fischer_burmeister(nu: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """phi(nu, -g) = nu - g - sqrt(nu^2 + g^2) and its partial derivatives in nu and g.

    phi = 0 exactly when nu >= 0, g <= 0 and nu g = 0 (a contact's complementarity). At the
    kink nu = g = 0 the derivatives are those of the direction (1, -1), a generalised gradient.
    """
    nu, g = np.asarray(nu, dtype=float), np.asarray(g, dtype=float)
    r = np.hypot(nu, g)
    safe = np.where(r > 0, r, 1.0)
    d_nu = np.where(r > 0, 1.0 - nu / safe, 1.0 - 1.0 / np.sqrt(2.0))
    d_g = np.where(r > 0, -1.0 - g / safe, -1.0 + 1.0 / np.sqrt(2.0))
    return nu - g - r, d_nu, d_g
