"""Iterations, finishes and costs of the built-in robots' instances, to check that a change of
code changes no iterate: run it before and after, then compare the two files.

    python scripts/fingerprint.py --out before.json [--robots manipulator spacecraft] [--seeds 0-9]
    python scripts/fingerprint.py --compare before.json after.json
"""

from __future__ import annotations

import argparse
import json
import sys


def fingerprint(robots: list[str], seeds: list[int]) -> list[dict]:
    from escp_drake import solve
    from escp_drake.benchmark.instances import make_instance

    rows = []
    for robot in robots:
        for seed in seeds:
            inst = make_instance(robot, seed)
            r = solve(inst.problem)
            rows.append(
                {
                    "robot": robot,
                    "seed": seed,
                    "status": r.status.value,
                    "iterations": r.iterations,
                    "finished_by": r.finished_by,
                    "cost": r.cost,
                    "coarse_iterations": None if r.coarse is None else r.coarse.iterations,
                }
            )
            print(json.dumps(rows[-1]), flush=True)
    return rows


def compare(a: str, b: str, tolerance: float) -> int:
    before, after = (json.load(open(p)) for p in (a, b))
    key = lambda r: (r["robot"], r["seed"])  # noqa: E731
    after_by = {key(r): r for r in after}
    differ = 0
    for r in before:
        s = after_by.get(key(r))
        same = s is not None and all(r[f] == s[f] for f in ("status", "iterations", "finished_by", "coarse_iterations"))
        same = same and abs(r["cost"] - s["cost"]) <= tolerance * max(1.0, abs(r["cost"]))
        differ += not same
        print(f"{r['robot']:12s} {r['seed']:3d} {'same' if same else 'DIFFERENT'}  {r} {'' if same else s}")
    print(f"{len(before) - differ} of {len(before)} the same (cost to {tolerance:g})")
    return 1 if differ else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out")
    ap.add_argument("--robots", nargs="+", default=["manipulator", "spacecraft"])
    ap.add_argument("--seeds", default="0-9", help="a range a-b, or a comma-separated list")
    ap.add_argument("--compare", nargs=2, metavar=("BEFORE", "AFTER"))
    ap.add_argument("--tolerance", type=float, default=1e-12)
    args = ap.parse_args()
    if args.compare:
        return compare(*args.compare, args.tolerance)
    if "-" in args.seeds:
        lo, hi = map(int, args.seeds.split("-"))
        seeds = list(range(lo, hi + 1))
    else:
        seeds = [int(s) for s in args.seeds.split(",")]
    rows = fingerprint(args.robots, seeds)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
