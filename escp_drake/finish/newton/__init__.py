"""The KKT Newton finish: Newton's method on the KKT conditions of the discrete problem: the quadratic finish of E-SCP.

**Why.** The LEOCP keeps the cost's Hessian but linearises the dynamics, so it never sees
their curvature: near a solution the SCP iterates converge only linearly (docs/design.md,
"The defaults"). A fixed point of the SCP, with the trust region
inactive, is a KKT point of the discrete problem that the LEOCP linearises:

    minimise   J(z) = sum_k h_k u_k' R u_k + omega sum_k w_k sum_j max(0, g_j(x_k))
    subject to r_k(x_k, x_{k+1}, u_k) = 0          (the discrete dynamics, escp_drake/transcription/discretization.py)
               G^i(x_{k_i}) = 0                    (waypoints and goal)
               u_k in U

with z = (x_1..x_{K-1}, u_0..u_{K-2}) (x_0 = x0 is fixed). At a solution that keeps every
penalised row, the hinge contributes lambda_kj grad g_j(x_k) with lambda_kj in
[0, omega w_k], its subdifferential, and lambda_kj g_j(x_k) = 0. Newton's method on these
conditions reaches that point in a few steps:

    F(z, y, lambda) = [ grad J + A' y + Gc' lambda ;  c(z) ;  phi(lambda / (omega w), -g_c(z)) ] = 0

Here:
- c collects the equality rows (dynamics, G^i, and the active bounds and balls of U), and A = dc/dz;
- g_c are the *contact candidates*: the rows within ``contact_band`` of their kink, or with a
  positive hinge multiplier in the LEOCP duals;
- phi(a, b) = a + b - sqrt(a^2 + b^2) is the Fischer-Burmeister function (the shooting's,
  escp_drake/finish/shooting.py), zero exactly when a >= 0, b >= 0 and a b = 0. With it the method
  finds which candidates touch (the LEOCP's
  linearised rows touch at more knots than the converged trajectory does), which a fixed
  active set cannot.

Each step solves J_F d = -F with the sparse LU of

    J_F = [ H            A'  Gc'       ]
          [ A            0   0         ]
          [ D_g Gc       0   D_nu / ow ]

where H = grad^2 J + sum_i y_i grad^2 c_i + sum_c lambda_c grad^2 g_c is the Lagrangian's
Hessian. Its parts:
- the dynamics' second derivatives (``discretization.dynamics_hessian``): of the system's
  closed-form Gauss step where it has one (the torus), else of F at the scheme's points, the
  system's own (``batch_weighted_hessian``: the torus, the flyers) or by central differences of its
  Jacobians (for a control-affine F, d^2F/du^2 = 0); the residual F itself stays exact, only the
  step is approximate;
- the contacts' second derivatives, by one-sided differences of the penalty's gradients (for signed
  distances of a plant with fewer positions than state coordinates, in the positions:
  ``SignedDistancePenalty.pair_hessians``);
- y I for each active ball.

D_nu gets 1e-9 added (``_DUAL_REGULARIZATION``): where two touching contacts share a gradient
(one knot against two adjoining boxes) J_F is singular without it, and F, hence the answer, does
not change. The steps are damped by a backtracking line search on |F|.

**Acceptance.** An answer is accepted only when it is a KKT point of the penalised problem:
- the scaled residual is at most ``tolerance``, or at most ``floor_tolerance`` where no step
  decreases it any more (rounding: the gradient rows are sums of about 10^3 terms);
- every contact multiplier is at most omega w_k (above it, the hinge would prefer to penetrate);
- every row that is not a candidate is <= 0;
- U holds, with the multipliers of the active bounds and balls of the right sign;
- it lies within ``max_distance`` times the last SCP step of the iterate, or twice the distance
  the SCP's geometric tail has still to go (step / (1 - r), r the steps' recent contraction),
  whichever is larger, so it is the point the SCP was converging to and not another;
- its cost is no higher than the iterate's, up to 1e-4 relative.

A violated row, bound or ball joins its set, and a bound or ball with the wrong sign leaves
it, for up to ``rounds`` rounds. If no round succeeds, SCP carries on.
"""

from .active_set import ActiveSet, Between, contact_set
from .finish import NewtonFinish
from .kkt_system import KktSystem
from .method import KktNewton, kkt_newton
from .parameters import NewtonParameters, NewtonReport

__all__ = [
    "ActiveSet",
    "Between",
    "KktNewton",
    "KktSystem",
    "NewtonFinish",
    "NewtonParameters",
    "NewtonReport",
    "contact_set",
    "kkt_newton",
]
