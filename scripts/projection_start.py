"""Experiment (not in the package): the LEOCP's step globalised by projection onto the dynamics.

Each iteration solves the LEOCP about a trajectory that satisfies the discrete dynamics
(x_{k+1} = Phi(x_k, u_k), the Gauss flow), with the goal rows elastic at weight ``--lam`` and a
hard trust region. Its plan (X + a dX, U + a dU) is then projected onto the dynamics by a
rollout under a time-varying LQR feedback about the plan (PRONTO's projection operator,
Hauser 2002): u_k = clip(U_k + a dU_k - K_k (x_k - X_k - a dX_k)). The rollout is accepted on
the l1 merit J + lam |goal rows| (Armijo, a in 1, 1/2, 1/4, 1/8), else Delta shrinks. Every
iterate is a trajectory of the plant; only the goal rows are violated, and less each time.

    python scripts/projection_start.py cart-pole --seeds 1,2 --iterations 100 --lam 1e5

Results are in docs/benchmarks.md ("Projection onto the dynamics").
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from escp_drake.robots.drake_models import example_problem
from escp_drake.scp.escp_solver import EscpSolver
from escp_drake.scp.parameters import EscpParameters, GustoParameters
from escp_drake.transcription import discretization


def tracking_gains(lin, h, R, goal_jacobian, q: float, terminal: float) -> np.ndarray:
    """Discrete LQR gains about the linearisation: stage weight q I, terminal terminal J'J, R h."""
    A = -np.linalg.solve(lin.jac_x1, lin.jac_x0)
    B = -np.linalg.solve(lin.jac_x1, lin.jac_u)
    K1, N, m = B.shape
    P = q * np.eye(N) + terminal * goal_jacobian.T @ goal_jacobian
    gains = np.zeros((K1, m, N))
    for k in range(K1 - 1, -1, -1):
        S = R * h[k] + B[k].T @ P @ B[k]
        gains[k] = np.linalg.solve(S, B[k].T @ P @ A[k])
        P = q * np.eye(N) + A[k].T @ P @ (A[k] - B[k] @ gains[k])
        P = 0.5 * (P + P.T)
    return gains


def rollout(p, X_plan, U_plan, gains, lower, upper):
    X, U = np.empty_like(X_plan), np.empty_like(U_plan)
    X[0] = p.x0
    for k in range(p.num_knots - 1):
        U[k] = np.clip(U_plan[k] - gains[k] @ (X[k] - X_plan[k]), lower, upper)
        X[k + 1] = discretization.gauss2_flow(p.system, X[k][None], U[k][None], p.steps[k : k + 1], p.substeps)[0][0]
    return X, U


def run(
    name: str, seed: int, iterations: int, lam: float, q: float, terminal: float, verbose: bool, region: bool = True
) -> None:
    p, _ = example_problem(name, seed)
    solver = EscpSolver(p, EscpParameters(coarse_start=None, finishes=(), gusto=GustoParameters(trust_region="hard")))
    builder = solver.builder
    R = p.cost_R
    lower, upper = p.system.control_set.lower, p.system.control_set.upper
    nd, nc = (p.num_knots - 1) * p.system.state_dim, sum(builder._constraint_rows)
    slack_weights = np.concatenate([np.full(nd, 1e6), np.full(nc, lam)])  # the dynamics rows stay (nearly) hard

    def merit(X, U, lin):
        goal = sum(float(np.abs(g).sum()) for g in lin.constraint_values)
        return solver.true_cost(X, U) + lam * goal, goal

    start = time.perf_counter()
    X, U = p.default_guess()
    lin = solver.loop.linearize(X, U)[0]
    phi, goal = merit(X, U, lin)
    delta = 0.5 if region else 1e8  # without a region the line search alone globalises (as DDP's)
    alphas = (1.0, 0.5, 0.25, 0.125) if region else tuple(0.5**i for i in range(11))
    for it in range(1, iterations + 1):
        builder.update(lin, delta, 10.0, 10.0)
        builder.set_elastic(True, lam)
        builder._elastic_cost.evaluator().UpdateCoefficients(np.concatenate([slack_weights, slack_weights]), 0.0)
        sol = builder.solve()
        if not sol.success:
            print(f"LEOCP failed: {sol.message}")
            break
        model = solver.true_cost(sol.X, sol.U) + lam * sum(float(np.abs(v).sum()) for v in sol.constraint_slack)
        predicted = phi - model
        gains = tracking_gains(lin.dynamics, p.steps, R, lin.constraint_jacobians[-1], q, terminal)
        accepted, alpha = False, 1.0
        for alpha in alphas:
            try:
                Xr, Ur = rollout(p, X + alpha * (sol.X - X), U + alpha * (sol.U - U), gains, lower, upper)
                lr = solver.loop.linearize(Xr, Ur)[0]
            except discretization.StageEquationsDiverged:
                continue
            phr, gr = merit(Xr, Ur, lr)
            if np.isfinite(phr) and phr <= phi - 1e-4 * alpha * max(predicted, 0.0):
                accepted = True
                break
        step_sq = float(np.max(np.sum((sol.X - X) ** 2, axis=1)))
        if accepted:
            X, U, lin, phi, goal = Xr, Ur, lr, phr, gr
            if not region:
                pass
            elif alpha == 1.0 and step_sq >= 0.25 * delta:
                delta = min(2.0 * delta, 0.5)
            elif alpha < 1.0:
                delta = max(0.5 * min(delta, step_sq), 1e-8)
        elif region:
            delta = 0.5 * min(delta, step_sq)
        if verbose:
            c = solver.true_cost(X, U)
            print(f"it {it} {'acc' if accepted else 'rej'} alpha {alpha} cost {c:.6g} goal {goal:.2e}")
    dyn = float(np.max(np.abs(lin.dynamics.residual)))
    print(
        f"{name} {seed}: {it} iterations, {time.perf_counter() - start:.1f} s, cost {solver.true_cost(X, U):.6g}, "
        f"goal rows {goal:.2e}, dynamics residual {dyn:.1e}",
        flush=True,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("example", choices=("pendulum", "cart-pole", "acrobot"))
    ap.add_argument("--seeds", default="1")
    ap.add_argument("--iterations", type=int, default=100)
    ap.add_argument("--lam", type=float, default=1e5)
    ap.add_argument("--q", type=float, default=1e-3)
    ap.add_argument("--terminal", type=float, default=1e3)
    ap.add_argument("--verbose", action="store_true")
    ap.add_argument("--no-region", action="store_true", help="no trust region: the line search alone")
    a = ap.parse_args()
    for seed in (int(s) for s in a.seeds.split(",")):
        run(a.example, seed, a.iterations, a.lam, a.q, a.terminal, a.verbose, not a.no_region)


if __name__ == "__main__":
    main()
