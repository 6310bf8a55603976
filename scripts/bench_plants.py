"""Drake's shipped models through the generic plant path: swing-ups validated on the plant itself,
and the arm through the plant path against arm.py on the same instances.

    python scripts/bench_plants.py --seed S [--instances 20] [--examples acrobot,cart-pole,pendulum]
                                   [--arm 10] [--jobs 2] [--out plants_S.json]

Instance i of seed S is example_problem(name, seed=1000 S + i) (robots/drake_models.py: the
perturbed hanging start, T, K and the torque bound there, a zero-control guess). A success is a
converged solve whose replay on the plant passes validate_on_plant.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np


def swing_up(name: str, seed: int, time_limit: float) -> dict:
    from escp_drake import EscpParameters, solve
    from escp_drake.robots.drake_models import example_problem
    from escp_drake.sim.plant_validation import validate_on_plant

    problem, model = example_problem(name, seed=seed)
    result = solve(problem, EscpParameters(time_limit=time_limit))
    report = validate_on_plant(problem, result, model, "torque") if result.converged else None
    return {
        "example": name,
        "seed": seed,
        "status": result.status.value,
        "success": bool(result.converged and report.passed),
        "iterations": result.iterations,
        "time": result.wall_time,
        "manifold_error": result.manifold_error,
        "dynamics_error": result.dynamics_error,
        "knot_deviation": None if report is None else report.knot_deviation,
        "cost": result.cost,
    }


def arm_pair(seed: int) -> dict:
    """arm_problem's instance, and the same posed by plant_problem alone, solved in turn."""
    from escp_drake import solve
    from escp_drake.robots.arm import PANDA_SDF, arm_problem
    from escp_drake.robots.plant_problem import plant_problem
    from escp_drake.robots.plant_system import load_plant

    reference, arm = arm_problem(seed=seed)
    model = load_plant(str(PANDA_SDF), scene=arm.scene)
    generic = plant_problem(
        model,
        "kinematic",
        reference.instance.start,
        reference.instance.goal,
        reference.horizon,
        reference.num_knots,
        initial_guess=reference.initial_guess,
        goal_rows="tangent",
        discretization=reference.discretization,
    )
    out = {"seed": seed}
    for label, problem in (("arm.py", reference), ("generic", generic)):
        r = solve(problem)
        out[label] = {"converged": r.converged, "time": r.wall_time, "cost": r.cost, "iterations": r.iterations}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--instances", type=int, default=20)
    ap.add_argument("--examples", default="acrobot,cart-pole,pendulum")
    ap.add_argument("--arm", type=int, default=0, help="arm instances to compare (0: none)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    names = [n for n in args.examples.split(",") if n]
    rows, arms = [], []
    with ProcessPoolExecutor(args.jobs) as pool:
        jobs = [
            pool.submit(swing_up, n, 1000 * args.seed + i, args.time_limit)
            for n in names
            for i in range(args.instances)
        ]
        for j in jobs:
            rows.append(j.result())
            r = rows[-1]
            print(json.dumps(r), flush=True)
    for i in range(args.arm):  # one at a time: the two solves of a pair are timed in the same process
        arms.append(arm_pair(1000 * args.seed + i))
        print(json.dumps(arms[-1]), flush=True)
    print("\n| example | seed | success | converged | median time (s) | max manifold error |")
    print("|---|---|---|---|---|---|")
    for n in names:
        mine = [r for r in rows if r["example"] == n]
        conv = [r for r in mine if r["status"] == "converged"]
        t = np.median([r["time"] for r in mine]) if mine else float("nan")
        me = max((r["manifold_error"] for r in conv), default=float("nan"))
        print(
            f"| {n} | {args.seed} | {sum(r['success'] for r in mine)}/{len(mine)} | {len(conv)} | {t:.2f} | {me:.1e} |"
        )
    if arms:
        ratios = [a["generic"]["time"] / a["arm.py"]["time"] for a in arms]
        same = sum(
            a["generic"]["iterations"] == a["arm.py"]["iterations"]
            and abs(a["generic"]["cost"] - a["arm.py"]["cost"]) <= 1e-8 * a["arm.py"]["cost"]
            for a in arms
        )
        print(
            f"\narm through the plant path: {same}/{len(arms)} with arm.py's iterations and cost (1e-8); "
            f"median time ratio generic / arm.py {np.median(ratios):.3f}; medians "
            f"{np.median([a['generic']['time'] for a in arms]):.3f} s and "
            f"{np.median([a['arm.py']['time'] for a in arms]):.3f} s"
        )
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"seed": args.seed, "swing_ups": rows, "arm": arms, "time": time.time()}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
