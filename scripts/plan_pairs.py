"""A model file out of the box: random start/goal pairs whose straight line hits a box or the robot
itself, planned as ``escp-drake plan MODEL --auto-filter --scene BOX`` plans them.

For pair i of seed S (numpy's generator on [S, i]): a start and a goal drawn within the joint
limits (a turn either way where a joint has none) until both keep the margin and the straight
line between them does not (PLAN_STEP apart); then ``plant_problem`` with the given
initialization, ``solve`` and the validation on the plant, as ``plan`` does. Prints each pair
and the count of converged-and-validated answers.

    python scripts/plan_pairs.py MODEL --package-path example-robot-data=DIR --scene BOX.json \
        --pairs 10 --seed S [--init auto|straight] [--weld-base BODY] [--horizon 5] [--knots 50]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from escp_drake import EscpParameters, solve
from escp_drake.robots.plant_problem import plant_problem, straight_line_clear
from escp_drake.robots.plant_system import load_plant
from escp_drake.sim.plant_validation import validate_on_plant


def sample_pair(model, rng: np.random.Generator, margin: float) -> tuple[np.ndarray, np.ndarray]:
    plant = model.plant
    lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    lo, hi = np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi)
    clear = lambda q: model.collision.min_distance(q, margin + 0.05) >= margin + 0.01
    for _ in range(10000):
        a, b = rng.uniform(lo, hi), rng.uniform(lo, hi)
        if clear(a) and clear(b) and not straight_line_clear(model, a, b, margin):
            return a, b
    raise RuntimeError("no pair found in 10000 draws")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model")
    ap.add_argument("--package-path", action="append", default=[], metavar="NAME=DIR")
    ap.add_argument("--scene", required=True)
    ap.add_argument("--weld-base", default=None)
    ap.add_argument("--pairs", type=int, default=10)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--init", default="auto", choices=["auto", "plan", "straight"])
    ap.add_argument("--horizon", type=float, default=5.0)
    ap.add_argument("--knots", type=int, default=50)
    ap.add_argument("--margin", type=float, default=0.02)
    args = ap.parse_args()
    packages = dict(item.split("=", 1) for item in args.package_path)
    model = load_plant(
        args.model, packages, scene=args.scene, weld_base=args.weld_base, auto_filter=True, margin=args.margin
    )
    print(f"filtered pairs: {', '.join(f'{a}/{b}' for a, b in model.filters) or 'none'}")
    ok = 0
    for i in range(args.pairs):
        a, b = sample_pair(model, np.random.default_rng([args.seed, i]), args.margin)
        t0 = time.perf_counter()
        problem = plant_problem(
            model, "kinematic", a, b, args.horizon, args.knots, margin=args.margin, initialization=args.init, seed=i
        )
        result = solve(problem, EscpParameters())
        report = validate_on_plant(problem, result, model, "kinematic")
        success = bool(result.converged and report.passed)
        ok += success
        planned = "route" if problem.initial_guess is not None else "straight"
        print(
            f"pair {i}: {'ok  ' if success else 'FAIL'} {result.status.value:16s} guess {planned:8s} "
            f"{time.perf_counter() - t0:5.1f} s  min distance {report.min_signed_distance:+.4f} m"
            + ("" if success else f"  {'; '.join(report.failures)[:120]}")
        )
    print(f"{ok}/{args.pairs} converged and validated (seed {args.seed}, init {args.init})")


if __name__ == "__main__":
    main()
