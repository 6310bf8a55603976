"""The results section of docs/benchmarks.md: one table per robot and method, made from bench runs.

    python scripts/results_tables.py --seed S [--trials N] [--jobs J] [--runs ROBOTS=METHODS ...]
                                     [--out DIR] [--write docs/benchmarks.md]

``--runs r1,r2=m1,m2[@N]`` (repeatable; the default below) runs ``escp-drake bench ROBOT --trials N
--seed S --methods m1,m2`` for each robot of the group (N: the group's own trials, else
``--trials``), reads each run's
summary.json, and prints (or, with ``--write``, puts between the file's ``<!-- results:begin -->``
and ``<!-- results:end -->`` lines) a table per robot and method with its command and one
"measured at" line: the commit, the date and the machine. Nothing in the tables is typed by hand.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"
# the robots with the methods that suit them (the unicycle's instances suit the escp variants only;
# the torque-driven plants are validated on the MultibodyPlant, crocoddyl-fddp needs .[crocoddyl])
RUNS = (
    "manipulator,spacecraft=escp,escp-plain,trajopt",
    "unicycle=escp,escp-plain",
    # (crocoddyl-fddp's Python port runs to its 60 s limit on most swing-ups: fewer trials there)
    "pendulum,cart-pole,acrobot=escp,drake-dircol-snopt,crocoddyl-fddp@6",
)


def _fmt(x, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def _iterations(x) -> str:
    """A mean of iterations; a method that reports none records -1 (an NLP solver's own count)."""
    return "-" if x is None or x < 0 else format(x, ".1f")


def _commit() -> str:
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True)
        return rev.stdout.strip() + ("+changes" if dirty.stdout.strip() else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _table(robot: str, method: str, command: str, summary: dict) -> list[str]:
    v = summary["methods"][method]
    return [
        f"#### {robot}, {method}",
        "",
        f"`{command}`",
        "",
        "| trials | success | false successes | manifold error (median) | wall time median / p90 (s) "
        "| fine iterations (mean) |",
        "|---|---|---|---|---|---|",
        f"| {v['trials']} | {v['successes']}/{v['trials']} | {v.get('false_successes', 0)} | "
        f"{_fmt(v['manifold_error']['median'], '.1e')} | {_fmt(v['solve_time_s']['median'], '.3f')} / "
        f"{_fmt(v['solve_time_s']['p90'], '.3f')} | {_iterations(v['iterations']['mean'])} |",
        "",
    ]


def _has(out: Path, methods: list[str], trials: int) -> bool:
    """``out`` holds a finished run of these methods with ``trials`` trials each."""
    try:
        summary = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError):
        return False
    return all(summary.get("methods", {}).get(m, {}).get("trials") == trials for m in methods)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--trials", type=int, default=30)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--runs", action="append", default=None, help="ROBOTS=METHODS, comma-separated lists")
    ap.add_argument("--out", default="out/results_tables")
    ap.add_argument("--write", default=None, help="the markdown file whose results section to replace")
    ap.add_argument("--commit", default=None, help="the commit the reused runs were measured at (default: HEAD)")
    ap.add_argument(
        "--reuse", action="store_true", help="keep a run in --out whose summary has these methods and trials"
    )
    args = ap.parse_args(argv)
    exe = Path(sys.executable).with_name("escp-drake")
    lines = [
        f"Measured at {args.commit or _commit()} on {time.strftime('%Y-%m-%d')}, {os.cpu_count()} cores "
        f"({platform.machine()}, Python {platform.python_version()}), seed {args.seed}, "
        f"by `python scripts/results_tables.py --seed {args.seed} --trials {args.trials}` (each table's "
        "command is its run's). Success counts the answers the Simulator validated; a false success is "
        "one its method reported converged and the Simulator rejected; the medians are over all trials.",
        "",
    ]
    groups = []
    for spec in args.runs or RUNS:
        robots, sep, methods = spec.partition("=")
        if not sep or not robots or not methods:
            print(f"error: --runs {spec!r}: expected ROBOTS=METHODS, e.g. manipulator=escp,trajopt", file=sys.stderr)
            return 2
        methods, _, count = methods.partition("@")
        trials = int(count) if count else args.trials
        groups += [(robot, methods, trials) for robot in robots.split(",")]
    for robot, methods, trials in groups:
        out = Path(args.out) / f"{robot}_{args.seed}"
        command = (
            f"escp-drake bench {robot} --trials {trials} --seed {args.seed} --methods {methods} "
            f"--jobs {args.jobs} --out DIR"
        )
        if not (args.reuse and _has(out, methods.split(","), trials)):
            run = [str(exe), "bench", robot, "--trials", str(trials), "--seed", str(args.seed)]
            run += ["--methods", methods, "--jobs", str(args.jobs), "--out", str(out), "--overwrite"]
            done = subprocess.run(run, capture_output=True, text=True)
            if done.returncode != 0:
                print(f"error: {' '.join(run)} exited {done.returncode}:\n{done.stderr[-2000:]}", file=sys.stderr)
                return 1
        summary = json.loads((out / "summary.json").read_text())
        for method in methods.split(","):
            lines += _table(robot, method, command, summary)
    text = "\n".join(lines).rstrip() + "\n"
    if args.write is None:
        print(text)
        return 0
    path = Path(args.write)
    doc = path.read_text()
    if BEGIN not in doc or END not in doc:
        print(f"error: {path} has no {BEGIN} ... {END} section", file=sys.stderr)
        return 2
    head, rest = doc.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    path.write_text(head + BEGIN + "\n" + text + END + tail)
    print(f"wrote the results section of {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
