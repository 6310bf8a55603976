"""Where E-SCP's time goes over many benchmark instances: the share of each phase of the solve.

Solves the benchmark's instances (instance seeds 0..n-1, as `escp-drake bench --seed 0`) with
the default parameters and prints the total wall time per phase (linearise, penalty and
constraint evaluation, program update, convex solve, the KKT Newton finish, the coarse start's
whole solve) with its share and its time per (fine) SCP iteration, and the time outside the phases.

    python scripts/bench_phases.py [manipulator|spacecraft] [--instances 20]
"""

from __future__ import annotations

import argparse

import numpy as np

from escp_drake import solve
from escp_drake.benchmark.instances import make_instance


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("robot", nargs="?", default="manipulator", choices=("manipulator", "spacecraft"))
    ap.add_argument("--instances", type=int, default=20)
    args = ap.parse_args()
    totals: dict[str, float] = {}
    iterations, walls, coarse = [], [], []
    for seed in range(args.instances):
        result = solve(make_instance(args.robot, seed).problem)
        for phase, seconds in result.phase_times().items():
            totals[phase] = totals.get(phase, 0.0) + seconds
        iterations.append(result.iterations)
        coarse.append(result.coarse.iterations if result.coarse is not None else 0)
        walls.append(result.wall_time)
    wall, its = sum(walls), sum(iterations)
    print(
        f"{args.robot}, {args.instances} instances: wall {wall:.2f} s in all, median {np.median(walls):.3f} s, "
        f"mean SCP iterations {np.mean(iterations):.1f} (and {np.mean(coarse):.1f} on the coarse grid)"
    )
    for phase, seconds in totals.items():
        per = "" if phase in ("newton", "shooting", "coarse") else f"  ({1e3 * seconds / its:.1f} ms per SCP iteration)"
        print(f"  {phase:12s} {seconds:7.2f} s  {100 * seconds / wall:5.1f} %{per}")
    rest = wall - sum(totals.values())
    print(
        f"  {'elsewhere':12s} {rest:7.2f} s  {100 * rest / wall:5.1f} %  "
        "(evaluations for the result, duals, bookkeeping)"
    )


if __name__ == "__main__":
    main()
