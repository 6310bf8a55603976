"""Drake's DirectCollocation against escp on the swing-ups of Drake's shipped models (the instances of
scripts/bench_plants.py): the same start, goal, horizon, knots, torque bound, cost sum h u^2, and
zero-control guess (the state held at the start).

    python scripts/bench_dircol.py --seed S [--instances 20] [--examples acrobot,cart-pole,pendulum]
                                   [--solver snopt|ipopt] [--with-escp]

DirectCollocation is posed the way Drake's examples pose it: the plant alone (no SceneGraph), its
state (q, v) in joint angles (the Euclidean chart), cubic states and first-order-hold inputs on K
knots with equal, fixed steps h = T / (K - 1), the running cost u' u (trapezoidal), the bound on u
at every knot. Its answer is a success when the solver reports one; it is then replayed on the
plant with the input held at its interval means (escp's discretisation of controls) and the final
state's distance to the goal is reported: a first-order-hold plan held piecewise constant drifts.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def dircol(name: str, seed: int, solver_name: str) -> dict:
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.planning import DirectCollocation
    from pydrake.solvers import IpoptSolver, SnoptSolver
    from pydrake.trajectories import PiecewisePolynomial

    from escp_drake.robots.drake_models import DRAKE_EXAMPLES, example_problem
    from escp_drake.robots.plant_system import drake_model

    ex = DRAKE_EXAMPLES[name]
    problem, model = example_problem(name, seed=seed)  # the same start as escp's instance
    emb = model.embedding
    q0 = emb.positions(problem.x0[None, : emb.position_dim])[0]
    v0 = problem.x0[emb.position_dim :]
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(drake_model(ex.path))
    plant.Finalize()
    context = plant.CreateDefaultContext()
    K, T = ex.knots, ex.horizon
    h = T / (K - 1)
    start = time.perf_counter()
    dc = DirectCollocation(plant, context, K, h, h, plant.get_actuation_input_port().get_index())
    prog = dc.prog()
    dc.AddEqualTimeIntervalsConstraints()
    u = dc.input()
    for i in range(plant.num_actuators()):
        dc.AddConstraintToAllKnotPoints(u[i] <= ex.bound)
        dc.AddConstraintToAllKnotPoints(-ex.bound <= u[i])
    x0 = np.concatenate([q0, v0])
    xf = np.concatenate([np.asarray(ex.goal, dtype=float), np.zeros(plant.num_velocities())])
    prog.AddBoundingBoxConstraint(x0, x0, dc.initial_state())
    prog.AddBoundingBoxConstraint(xf, xf, dc.final_state())
    dc.AddRunningCost(u.dot(u))
    dc.SetInitialTrajectory(
        PiecewisePolynomial(), PiecewisePolynomial.FirstOrderHold([0.0, T], np.column_stack([x0, x0]))
    )
    solver = SnoptSolver() if solver_name == "snopt" else IpoptSolver()
    result = solver.Solve(prog)
    wall = time.perf_counter() - start
    ok = bool(result.is_success())
    out = {"example": name, "seed": seed, "solver": solver_name, "success": ok, "time": wall}
    if ok:
        u_traj = dc.ReconstructInputTrajectory(result)
        times = np.linspace(0.0, T, K)
        # the interval means of the first-order-hold input, held: escp's cost and its replay
        U = np.array([0.5 * (u_traj.value(a) + u_traj.value(b)).reshape(-1) for a, b in zip(times[:-1], times[1:])])
        out["cost"] = float(h * np.sum(U**2))
        ctx = plant.CreateDefaultContext()
        plant.SetPositions(ctx, q0)
        plant.SetVelocities(ctx, v0)
        from pydrake.systems.analysis import Simulator

        sim = Simulator(plant, ctx)
        port = plant.get_actuation_input_port()
        for k in range(K - 1):
            port.FixValue(ctx, U[k])
            sim.AdvanceTo(times[k + 1])
        q, v = plant.GetPositions(ctx), plant.GetVelocities(ctx)
        wrapped = np.angle(np.exp(1j * (q - xf[: len(q)])))
        out["replay_error"] = float(max(np.abs(wrapped).max(), np.abs(v).max()))
    return out


def escp(name: str, seed: int) -> dict:
    from escp_drake import solve
    from escp_drake.robots.drake_models import example_problem
    from escp_drake.sim.plant_validation import validate_on_plant

    problem, model = example_problem(name, seed=seed)
    r = solve(problem)
    ok = bool(r.converged and validate_on_plant(problem, r, model, "torque").passed)
    return {"example": name, "seed": seed, "solver": "escp", "success": ok, "time": r.wall_time, "cost": r.cost}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--instances", type=int, default=20)
    ap.add_argument("--examples", default="acrobot,cart-pole,pendulum")
    ap.add_argument("--solver", choices=["snopt", "ipopt"], default="snopt")
    ap.add_argument("--with-escp", action="store_true", help="also solve each instance by escp")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    rows = []
    for name in [n for n in args.examples.split(",") if n]:
        for i in range(args.instances):
            seed = 1000 * args.seed + i
            rows.append(dircol(name, seed, args.solver))
            print(json.dumps(rows[-1]), flush=True)
            if args.with_escp:
                rows.append(escp(name, seed))
                print(json.dumps(rows[-1]), flush=True)
    print("\n| example | method | success | median time (s) | median replay error |")
    print("|---|---|---|---|---|")
    for name in dict.fromkeys(r["example"] for r in rows):
        for method in dict.fromkeys(r["solver"] for r in rows):
            mine = [r for r in rows if r["example"] == name and r["solver"] == method]
            errs = [r["replay_error"] for r in mine if "replay_error" in r]
            err = f"{np.median(errs):.2e}" if errs else "-"
            ok = sum(r["success"] for r in mine)
            print(f"| {name} | {method} | {ok}/{len(mine)} | {np.median([r['time'] for r in mine]):.2f} | {err} |")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
