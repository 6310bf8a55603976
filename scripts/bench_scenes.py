"""Speed in the robots' scenes: signed distances and E-SCP solves of the default instances.

    python scripts/bench_scenes.py [--repeats 7]

1. Signed distances and their gradients (SceneGraph + chain rule) for all 120 knots of the
   default arm instance, at the straight-line guess and at the solution: median of repeats.
2. Full E-SCP solves of the default arm instance and of the default spacecraft instances
   (the project's ISS module and the authors' ISS corner, both packaged): median wall
   time over repeats and the per-phase breakdown of one solve.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from escp_drake import solve
from escp_drake.robots.arm import arm_problem
from escp_drake.robots.spacecraft import spacecraft_problem


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def bench_solve(name: str, make, repeats: int) -> None:
    problem = make()
    results = [solve(problem) for _ in range(repeats)]
    r = results[0]
    walls = [x.wall_time for x in results]
    phases = r.phase_times()
    total = sum(phases.values())
    pen = problem.penalties[0]
    print(
        f"{name}: status {r.status.value}, {r.iterations} iterations, median wall {np.median(walls):.3f} s "
        f"(min {min(walls):.3f}, max {max(walls):.3f}, {repeats} runs); cost {r.cost:.5g}; "
        f"dynamics error {r.dynamics_error:.1e}; manifold error {r.manifold_error:.1e}; "
        f"min signed distance {pen.min_distance(r.states):.4f} m"
    )
    print(
        "    per phase (one solve): "
        + ", ".join(
            f"{k} {v * 1e3:.1f} ms ({100 * v / total:.0f} %, {v / r.iterations * 1e3:.2f} ms/iteration)"
            for k, v in phases.items()
        )
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    problem, arm = arm_problem(seed=1)
    pen = problem.penalties[0]
    X0 = problem.initial_guess[0]
    result = solve(problem)
    for label, X in (("straight-line guess", X0), ("solution", result.states)):
        t = median_time(lambda: pen.evaluate(X), args.repeats * 3)
        print(f"arm signed distances + gradients, 120 knots, at the {label}: median {t * 1e3:.2f} ms")
    bench_solve("arm, table_shelves, seed 1", lambda: arm_problem(seed=1, arm=arm)[0], args.repeats)
    bench_solve("spacecraft, iss_module, seed 1", lambda: spacecraft_problem(seed=1)[0], args.repeats)
    bench_solve(
        "spacecraft, iss_corner, seed 2",
        lambda: spacecraft_problem(scene="iss_corner", seed=2)[0],
        max(3, args.repeats // 2),
    )


if __name__ == "__main__":
    main()
