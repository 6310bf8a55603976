"""Validation figures of the default instances and the time validation adds to a solve.

python scripts/bench_validation.py [--repeats 5]
"""

from __future__ import annotations

import argparse

import numpy as np

from escp_drake import solve
from escp_drake.robots.arm import arm_problem
from escp_drake.robots.spacecraft import spacecraft_problem
from escp_drake.sim.validation import validate


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    for name, make in (
        ("manipulator, table_shelves, seed 1", lambda: arm_problem(seed=1)),
        ("spacecraft, iss_module, seed 1", lambda: spacecraft_problem(seed=1)),
    ):
        problem, robot = make()
        result = solve(problem)
        reports = [validate(problem, result, robot) for _ in range(args.repeats)]
        r = reports[0]
        vt = float(np.median([x.wall_time for x in reports]))
        print(
            f"{name}: solve {result.wall_time:.3f} s, validation median {vt:.3f} s "
            f"(+{100 * vt / result.wall_time:.0f} % of the solve), {len(r.trajectory.times)} samples"
        )
        print("  " + r.summary().replace("\n", "\n  "))


if __name__ == "__main__":
    main()
