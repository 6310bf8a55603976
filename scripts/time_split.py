"""Where the time goes, before and after: one table per robot from two source trees, measured in one run.

Each tree (a checkout of escp_drake, e.g. a ``git worktree`` of an earlier commit, and this
one) solves the same benchmark instances in a child process of its own; the trees alternate,
``--rounds`` times, and each instance keeps its fastest solve per tree, so that a noisy spell
of the shared machine falls on both. Prints, per robot, the mean milliseconds per instance of
each phase (``ScpResult.phase_times``; "elsewhere" is the wall time outside them), the median
wall time, and the median over instances of the after/before ratio, with each instance's status.

    python scripts/time_split.py --before /tmp/base --after . --robots manipulator spacecraft --seeds 0-9
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import numpy as np

_CHILD = r"""
import json, sys
from escp_drake import solve
from escp_drake.benchmark.instances import make_instance
robot, seeds = sys.argv[1], [int(s) for s in sys.argv[2].split(",")]
solve(make_instance(robot, seeds[0]).problem)  # imports and first-call caches out of the figures
rows = []
for seed in seeds:
    r = solve(make_instance(robot, seed).problem)
    rows.append(dict(seed=seed, wall=r.wall_time, phases=r.phase_times(), status=r.status.value, cost=float(r.cost)))
print(json.dumps(rows))
"""

_LOOP_CHILD = r"""
import json, sys
from escp_drake.control.spacecraft_loop import spacecraft_closed_loop
rows = []
for seed in [int(s) for s in sys.argv[2].split(",")]:
    r = spacecraft_closed_loop(seed=seed, disturbance=1.0, closed=True)
    rows.append(dict(seed=seed, success=bool(r.success), **{k: r.statistics[k] for k in ("p50", "p99", "fallbacks")}))
print(json.dumps(rows))
"""


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return out


def _run(tree: str, robot: str, seeds: list[int], child: str = _CHILD) -> list[dict]:
    env = dict(os.environ, PYTHONPATH=os.path.abspath(tree))
    out = subprocess.run(
        [sys.executable, "-c", child, robot, ",".join(map(str, seeds))],
        env=env,
        cwd="/",
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def _table(robot: str, runs: dict[str, dict[int, dict]], seeds: list[int]) -> str:
    names = list(runs)
    phases = list(dict.fromkeys(p for name in names for r in runs[name].values() for p in r["phases"]))
    title = f"**{robot}**, instances {seeds[0]}-{seeds[-1]} ({len(seeds)}), ms per instance (share of the wall time)"
    lines = [title, ""]
    lines.append("| phase | " + " | ".join(names) + " |")
    lines.append("|---|" + "---|" * len(names))
    walls = {name: np.mean([runs[name][s]["wall"] for s in seeds]) for name in names}
    for phase in phases + ["elsewhere", "wall"]:
        cells = []
        for name in names:
            rows = [runs[name][s] for s in seeds]
            if phase == "wall":
                ms = walls[name]
            elif phase == "elsewhere":
                ms = np.mean([r["wall"] - sum(r["phases"].values()) for r in rows])
            else:
                ms = np.mean([r["phases"].get(phase, 0.0) for r in rows])
            cells.append(f"{1e3 * ms:.1f} ({100 * ms / walls[name]:.0f} %)")
        lines.append(f"| {phase} | " + " | ".join(cells) + " |")
    medians = {name: np.median([runs[name][s]["wall"] for s in seeds]) for name in names}
    lines.append("")
    lines.append("median wall: " + ", ".join(f"{name} {1e3 * m:.0f} ms" for name, m in medians.items()))
    if len(names) == 2:
        a, b = names
        ratio = np.median([runs[b][s]["wall"] / runs[a][s]["wall"] for s in seeds])
        lines.append(f"median per-instance ratio {b}/{a}: {ratio:.2f}")
        same = sum(runs[a][s]["status"] == runs[b][s]["status"] for s in seeds)
        lines.append(
            f"same status on {same}/{len(seeds)}; statuses ({b}): "
            + ", ".join(f"{s}:{runs[b][s]['status']}" for s in seeds)
        )
    return "\n".join(lines)


def _loop_table(runs: dict[str, dict[int, dict]], seeds: list[int]) -> str:
    lines = [f"**the flyer's closed loop**, runs {', '.join(map(str, seeds))}: warm replans (ms)", ""]
    lines.append("| tree | median of the runs' p50 | median of their p99 | successes | fallbacks |")
    lines.append("|---|---|---|---|---|")
    for name, rows in runs.items():
        r = [rows[s] for s in seeds]
        lines.append(
            f"| {name} | {1e3 * np.median([x['p50'] for x in r]):.0f} | {1e3 * np.median([x['p99'] for x in r]):.0f} "
            f"| {sum(x['success'] for x in r)}/{len(r)} | {sum(x['fallbacks'] for x in r)} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", required=True, help="the earlier tree (a folder holding escp_drake/)")
    ap.add_argument("--after", default=".", help="the later tree (default: this one)")
    ap.add_argument("--robots", nargs="*", default=["manipulator", "spacecraft", "unicycle"])
    ap.add_argument("--seeds", default="0-9", help="instance seeds, e.g. 0-9 or 3,17,40")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument(
        "--loop-seeds", default=None, help="also the flyer's closed loop on these run seeds (e.g. 601000-601009)"
    )
    args = ap.parse_args()
    seeds = _seeds(args.seeds)
    trees = {"before": args.before, "after": args.after}
    if args.loop_seeds:
        loop_seeds = _seeds(args.loop_seeds)
        loops: dict[str, dict[int, dict]] = {name: {} for name in trees}
        for _ in range(args.rounds):
            for name, tree in trees.items():
                for row in _run(tree, "spacecraft", loop_seeds, _LOOP_CHILD):
                    best = loops[name].get(row["seed"])
                    if best is None or row["p50"] < best["p50"]:
                        loops[name][row["seed"]] = row
        print(_loop_table(loops, loop_seeds), "\n", flush=True)
    for robot in args.robots:
        runs: dict[str, dict[int, dict]] = {name: {} for name in trees}
        for _ in range(args.rounds):
            for name, tree in trees.items():
                for row in _run(tree, robot, seeds):
                    best = runs[name].get(row["seed"])
                    if best is None or row["wall"] < best["wall"]:
                        runs[name][row["seed"]] = row
        print(_table(robot, runs, seeds), "\n", flush=True)


if __name__ == "__main__":
    main()
