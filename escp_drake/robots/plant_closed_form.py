"""A plant's forward dynamics in closed form: M(q), the generalized forces and their derivatives,
from the plant's own symbolic scalar type, compiled to numpy over all knots at once.

With g(q, v) = tau(q, v) - C(q, v) v (the force elements' generalized forces less the bias term),

    a = M(q)^-1 (B u + g),
    da/dq_i = M^-1 (dg/dq_i - dM/dq_i a),    da/dv = M^-1 dg/dv,    da/du = M^-1 B,

every term read from ``MultibodyPlant<Expression>`` (``plant.ToSymbolic()``) and differentiated
symbolically, so the MultibodyPlant stays the source of truth and the derivatives are exact, as
the AutoDiffXd route's are (tests/robots/test_plant_closed_form.py compares them). Why: the
AutoDiffXd route costs a few hundred microseconds of Python per point, and the Gauss step of a
torque plant evaluates the Jacobians at two stage points per interval in every Newton iteration;
compiled, all the points take one pass of numpy.

``ClosedFormDynamics.build`` returns None where the plant cannot take this route (its symbolic
plant fails, a node the compiler lacks, or more distinct nodes than ``max_nodes``: a long chain's
mass matrix grows with the chain), and the caller keeps the AutoDiffXd route.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from .expression_compiler import UnsupportedExpression, compile_expressions

MAX_NODES = 20000  # distinct nodes of M, g and their derivatives beyond which the AutoDiffXd route is kept
# velocities beyond which the symbolic plant is not tried: its mass matrix's tree grows with the chain
# (docs/benchmarks.md, "A torque plant's linearisation")
MAX_VELOCITIES = 3


class ClosedFormDynamics:
    """M(q), g(q, v) and their derivatives as compiled functions of (q, v) (the module's docstring)."""

    def __init__(self, nq: int, nv: int, B: np.ndarray, values, derivatives):
        self.nq, self.nv, self.B = nq, nv, np.asarray(B, dtype=float)
        self._values = values  # (q, v) -> [vec(M), g]
        self._derivatives = derivatives  # (q, v) -> [vec(M), g, vec(dM/dq), vec(dg/dq), vec(dg/dv)]
        self.num_nodes = values.num_nodes + derivatives.num_nodes

    @classmethod
    def build(cls, plant, B: np.ndarray, max_nodes: int = MAX_NODES) -> Optional["ClosedFormDynamics"]:
        """The closed form of ``plant`` with actuation matrix B, or None where it cannot be had."""
        if plant.num_velocities() > MAX_VELOCITIES:
            return None
        try:
            return cls._build(plant, B, max_nodes)
        except (UnsupportedExpression, RuntimeError, TypeError):
            return None

    @classmethod
    def _build(cls, plant, B, max_nodes):
        import pydrake.symbolic as sym
        from pydrake.multibody.tree import MultibodyForces_

        nq, nv = plant.num_positions(), plant.num_velocities()
        if nq != nv:  # quaternion coordinates: q' is not v, and the AutoDiffXd route handles them
            raise UnsupportedExpression("positions and velocities differ in number")
        splant = plant.ToSymbolic()
        ctx = splant.CreateDefaultContext()
        q, v = sym.MakeVectorVariable(nq, "q"), sym.MakeVectorVariable(nv, "v")
        splant.SetPositions(ctx, q)
        splant.SetVelocities(ctx, v)
        M = splant.CalcMassMatrix(ctx)
        forces = MultibodyForces_[sym.Expression](splant)
        splant.CalcForceElementsContribution(ctx, forces)
        with np.errstate(invalid="ignore"):  # numpy reads stale floating-point flags after object-array ops
            g = splant.CalcGeneralizedForces(ctx, forces) - splant.CalcBiasTerm(ctx)
        variables = list(q) + list(v)
        values = [M[i, j] for i in range(nv) for j in range(nv)] + list(g)
        dM = [M[i, j].Differentiate(q[c]) for i in range(nv) for j in range(nv) for c in range(nq)]
        dgq = [g[i].Differentiate(q[c]) for i in range(nv) for c in range(nq)]
        dgv = [g[i].Differentiate(v[c]) for i in range(nv) for c in range(nv)]
        f_values = compile_expressions(values, variables, max_nodes)
        f_all = compile_expressions(values + dM + dgq + dgv, variables, max_nodes)
        return cls(nq, nv, B, f_values, f_all)

    def _mass_and_forces(self, out: np.ndarray):
        nv = self.nv
        K = out.shape[0]
        return out[:, : nv * nv].reshape(K, nv, nv), out[:, nv * nv : nv * nv + nv]

    def accelerations(self, Q: np.ndarray, V: np.ndarray, U: np.ndarray) -> np.ndarray:
        """a(q, v, u) (K, nv)."""
        M, g = self._mass_and_forces(self._values(np.concatenate([Q, V], axis=1)))
        return np.linalg.solve(M, (U @ self.B.T + g)[:, :, None])[:, :, 0]

    def input_matrices(self, Q: np.ndarray) -> np.ndarray:
        """M(q)^-1 B (K, nv, nu)."""
        M, _ = self._mass_and_forces(self._values(np.concatenate([Q, np.zeros((Q.shape[0], self.nv))], axis=1)))
        return np.linalg.solve(M, np.broadcast_to(self.B, (Q.shape[0],) + self.B.shape))

    def jacobians(self, Q: np.ndarray, V: np.ndarray, U: np.ndarray):
        """(a (K, nv), da/dq (K, nv, nq), da/dv (K, nv, nv), da/du (K, nv, nu))."""
        nq, nv = self.nq, self.nv
        out = self._derivatives(np.concatenate([Q, V], axis=1))
        K = out.shape[0]
        M, g = self._mass_and_forces(out)
        o = nv * nv + nv
        dM = out[:, o : o + nv * nv * nq].reshape(K, nv, nv, nq)
        o += nv * nv * nq
        dgq = out[:, o : o + nv * nq].reshape(K, nv, nq)
        dgv = out[:, o + nv * nq :].reshape(K, nv, nv)
        Bb = np.broadcast_to(self.B, (K,) + self.B.shape)
        # one factorisation of M per point for every right-hand side
        rhs = np.concatenate([(U @ self.B.T + g)[:, :, None], dgv, Bb], axis=2)
        sol = np.linalg.solve(M, rhs)
        a, da_dv, da_du = sol[:, :, 0], sol[:, :, 1 : 1 + nv], sol[:, :, 1 + nv :]
        da_dq = np.linalg.solve(M, dgq - np.einsum("kijc,kj->kic", dM, a))
        return a, da_dq, da_dv, da_du
