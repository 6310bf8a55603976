"""Where the time of one E-SCP iteration goes, on the arm-sized problem (T^7 in R^14, 120 knots).

Prints, per configuration, the median per-iteration time of each phase (linearise,
constraint evaluation, program update, convex solve) over all iterations of several seeded
solves, the median iterations and wall time per solve, and the converged errors. The
work outside the convex solve (linearise + constraints + update) is the engine's own
overhead per iteration.

    python scripts/bench_iteration.py [--seeds 5] [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from escp_drake import ConvexSolverParameters, EscpParameters, GustoParameters, solve
from escp_drake.examples import attitude_slew, torus_arm

CONFIGS = [
    ("torus, penalty TR, clarabel (default)", torus_arm, {}, {}),
    ("torus, quadratic TR, clarabel", torus_arm, {}, {"trust_region": "quadratic", "delta0": 10.0}),
    ("torus, hard TR, clarabel", torus_arm, {}, {"trust_region": "hard"}),
    ("torus, quadratic TR, osqp", torus_arm, {}, {"solver": "osqp", "trust_region": "quadratic", "delta0": 10.0}),
    ("torus, trapezoidal rule", torus_arm, {"discretization": "trapezoidal"}, {}),
    ("torus, Jacobians by Drake autodiff", torus_arm, {"autodiff": True}, {}),
    ("attitude S^3 x R^3, midpoint", attitude_slew, {}, {}),
    ("attitude S^3 x R^3, trapezoidal", attitude_slew, {"discretization": "trapezoidal"}, {}),
]


def run(make, problem_kw, param_kw, seeds):
    per_iter = {"linearize": [], "constraints": [], "update": [], "solve": []}
    outside, iters, walls, dyn, man, statuses = [], [], [], [], [], []
    for seed in seeds:
        kw = dict(problem_kw)
        autodiff = kw.pop("autodiff", False)
        problem = make(seed=seed, **kw)
        if autodiff:
            problem.system = dataclasses.replace(problem.system, batch_jacobian=None, batch_dynamics=None)
        scp = {k: v for k, v in param_kw.items() if k != "solver"}
        convex = ConvexSolverParameters(name=param_kw["solver"]) if "solver" in param_kw else ConvexSolverParameters()
        result = solve(problem, EscpParameters(gusto=GustoParameters(**scp), convex=convex))
        for rec in result.history:
            per_iter["linearize"].append(rec.time_linearize)
            per_iter["constraints"].append(rec.time_constraints)
            per_iter["update"].append(rec.time_update)
            per_iter["solve"].append(rec.time_solve)
            outside.append(rec.time_linearize + rec.time_constraints + rec.time_update)
        iters.append(result.iterations)
        walls.append(result.wall_time)
        dyn.append(result.dynamics_error)
        man.append(result.manifold_error)
        statuses.append(result.status.value)
    med = {k: 1e3 * float(np.median(v)) for k, v in per_iter.items()}
    return med, 1e3 * float(np.median(outside)), iters, walls, dyn, man, statuses


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="only the default configuration")
    args = ap.parse_args()
    seeds = list(range(args.seeds))
    configs = CONFIGS[:1] if args.quick else CONFIGS
    print(f"{len(seeds)} seeded solves per configuration; times are medians over all iterations (ms)")
    print(
        f"{'configuration':42s} {'linearize':>9s} {'constr':>7s} {'update':>7s} {'solve':>7s} {'outside':>8s} "
        f"{'iters':>6s} {'wall s':>7s} {'dyn err':>8s} {'man err':>8s}  status"
    )
    for name, make, pkw, prm in configs:
        med, outside, iters, walls, dyn, man, st = run(make, pkw, prm, seeds)
        print(
            f"{name:42s} {med['linearize']:9.2f} {med['constraints']:7.2f} {med['update']:7.2f} {med['solve']:7.2f} "
            f"{outside:8.2f} {np.median(iters):6.1f} {np.median(walls):7.3f} "
            f"{np.median(dyn):8.1e} {np.median(man):8.1e}  "
            f"{sum(s == 'converged' for s in st)}/{len(st)} converged",
            flush=True,
        )


if __name__ == "__main__":
    main()
