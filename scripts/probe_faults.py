"""Probe the installed CLI and API as a new user would: interrupts, kills, bad paths and arguments.

    python scripts/probe_faults.py [--wheel]

Prints one line per probe: what it did, what happened, and a verdict (``clear`` when the outcome
is the expected clear error or kept result, ``DEFECT`` otherwise), then the counts. ``--wheel``
also builds a wheel, installs it in a fresh venv and runs ``escp-drake demo`` from ``/``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = Path(sys.executable).parent
CLI = [str(BIN / "escp-drake")] if (BIN / "escp-drake").exists() else [sys.executable, "-m", "escp_drake"]
ROOT = Path(__file__).resolve().parents[1]
rows: list[tuple[str, str, bool]] = []


def probe(what: str, happened: str, ok: bool) -> None:
    rows.append((what, happened, ok))
    print(f"{'clear ' if ok else 'DEFECT'}  {what}: {happened}", flush=True)


def cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(CLI + list(args), capture_output=True, text=True, timeout=timeout)


def api(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)


def last_line(text: str) -> str:
    lines = [x for x in text.strip().splitlines() if x.strip()]
    return lines[-1][:140] if lines else ""


def lines(path: Path) -> int:
    return len(path.read_text().splitlines()) if path.exists() else 0


def main() -> int:
    tmp = Path(tempfile.mkdtemp(prefix="probe_"))
    (tmp / "F").write_text("a file")

    t = time.perf_counter()
    r = cli("bench", "spacecraft", "--trials", "2", "--methods", "escp", "--out", str(tmp / "F" / "sub"))
    probe(
        "1 bench --out through a file",
        f"exit {r.returncode} in {time.perf_counter() - t:.1f} s: {last_line(r.stderr)}",
        r.returncode == 2 and time.perf_counter() - t < 10,
    )

    out = tmp / "sigint"
    p = subprocess.Popen(
        CLI + ["bench", "spacecraft", "--trials", "8", "--methods", "escp", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    while lines(out / "results.jsonl") < 3 and p.poll() is None:
        time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    kept = lines(out / "results.jsonl")
    probe(
        "2 SIGINT at 3 of 8 trials",
        f"exit {p.returncode}, {kept} trials kept, summary {'written' if (out / 'summary.md').exists() else 'missing'}",
        p.returncode == 130 and kept >= 3 and (out / "summary.md").exists(),
    )
    r = cli("bench", "spacecraft", "--trials", "8", "--methods", "escp", "--out", str(out), "--resume")
    probe(
        "2b --resume after it",
        f"exit {r.returncode}, {lines(out / 'results.jsonl')} trials in all",
        r.returncode == 0 and lines(out / "results.jsonl") == 8,
    )

    out = tmp / "kill"
    p = subprocess.Popen(
        CLI + ["bench", "spacecraft", "--trials", "4", "--methods", "escp", "--jobs", "2", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    child = []
    while not child and p.poll() is None:
        child = subprocess.run(["pgrep", "-P", str(p.pid)], capture_output=True, text=True).stdout.split()
        time.sleep(0.1)
    if child:
        os.kill(int(child[0]), signal.SIGKILL)
    p.communicate(timeout=300)
    records = json.loads((out / "results.json").read_text()) if (out / "results.json").exists() else []
    crashed = [x for x in records if x["status"] == "crashed"]
    probe(
        "3 kill -9 of a trial's process (--jobs 2)",
        f"exit {p.returncode}, {len(records)} records, crashed: {crashed[0]['message'] if crashed else 'none'}",
        p.returncode == 0 and len(records) == 4 and len(crashed) == 1,
    )
    probe(
        "4 the killed trial's record",
        f"status {crashed[0]['status'] if crashed else '-'}, time {crashed[0]['solve_time_s'] if crashed else '-'}",
        bool(crashed) and crashed[0]["solve_time_s"] is None,
    )

    out = tmp / "twice"
    cli("bench", "spacecraft", "--trials", "1", "--methods", "escp", "--out", str(out))
    r = cli("bench", "spacecraft", "--trials", "1", "--methods", "escp", "--out", str(out))
    probe("5 two runs into one --out", f"second: exit {r.returncode}: {last_line(r.stderr)}", r.returncode == 2)

    r = api(
        "import numpy as np, escp_drake as ed\n"
        "s = ed.EmbeddedSystem('s', 3, 1, lambda x, u: np.array([u[0]]), "
        "lambda X: np.zeros(np.shape(X)[:-1] + (0,)), ed.ControlSet(dim=1))\n"
        "ed.Problem(s, 1.0, 5, np.zeros(3), [ed.PointwiseConstraint(1.0, matrix=np.eye(3), offset=np.ones(3))])"
    )
    probe("6 dynamics of length 1 for N = 3", last_line(r.stderr), "expected (3,)" in r.stderr)
    r = api(
        "import numpy as np\nfrom escp_drake.systems.unicycle import unicycle_problem, pose\n"
        "unicycle_problem(pose(0, 0, 0), pose(2, 0, 0), num_knots=10, "
        "initial_guess=(np.full((10, 4), 5.0), np.zeros((9, 2))))"
    )
    probe("7 a guess of all 5.0", last_line(r.stderr), "knot 0 is off the manifold" in r.stderr)
    r = api(
        "import numpy as np\nfrom escp_drake import EscpSolver, solve\n"
        "from escp_drake.benchmark.instances import make_instance\n"
        "p = make_instance('spacecraft', 3).problem; free = solve(p); s = EscpSolver(p); k = p.num_knots // 2\n"
        "b = free.states[k, 2] - 0.1; s.prog.AddBoundingBoxConstraint(-np.inf, b, s.builder.X[k, 2])\n"
        "r = s.solve(); print(r.status.value, r.states[k, 2] <= b + 1e-7, 'terms added by the user' in r.message)"
    )
    probe("8 a constraint added to EscpSolver.prog", r.stdout.strip()[:120], r.stdout.strip() == "converged True True")

    r = cli("demo", "torus", "--solver", "osqp")
    probe("9 demo torus --solver osqp", f"exit {r.returncode}", r.returncode == 0)
    r = cli("demo", "spacecraft", "--solver", "osqp")
    probe(
        "9b demo spacecraft --solver osqp (balls in U)",
        f"exit {r.returncode}: {last_line(r.stderr)}",
        r.returncode == 2,
    )

    for m in ("", ","):
        r = cli("bench", "spacecraft", "--methods", m, "--out", str(tmp / "m"))
        probe(
            f"10 --methods {m!r}",
            f"exit {r.returncode}: {last_line(r.stderr)}",
            r.returncode == 2 and "Traceback" not in r.stderr,
        )

    listed = tmp / "list.json"
    listed.write_text("[1, 2]")
    (tmp / "x.json").mkdir()
    closed = tmp / "closed.json"
    closed.write_text(json.dumps({"obstacle_spheres": [{"center": [0, 0, 0.5], "radius": 3.0}]}))
    for name, path in (
        ("a list at the top", listed),
        ("a folder x.json", tmp / "x.json"),
        ("no free configuration", closed),
    ):
        r = cli("demo", "manipulator", "--scene", str(path))
        probe(
            f"11 scene: {name}",
            f"exit {r.returncode}: {last_line(r.stderr)}",
            r.returncode == 2 and "Traceback" not in r.stderr,
        )

    for option in ("--html", "--plots"):
        t = time.perf_counter()
        r = cli("demo", "manipulator", option, str(tmp / "F" / "out"))
        probe(
            f"12 demo {option} through a file",
            f"exit {r.returncode} in {time.perf_counter() - t:.1f} s",
            r.returncode == 2 and "Traceback" not in r.stderr,
        )

    for args in (("--time-limit", "0"), ("--max-iterations", "0"), ("--scene", "nowhere"), ("--seed", "-1")):
        r = cli("bench", "spacecraft", "--methods", "escp", "--out", str(tmp / "b"), *args)
        probe(f"13 bench {' '.join(args)}", f"exit {r.returncode}: {last_line(r.stderr)}", r.returncode == 2)

    for group, kw in (
        ("EscpParameters", "time_limit=True"),
        ("GustoParameters", "trust_region_tolerance=True"),
        ("EscpParameters", "verbose='yes'"),
        ("GustoParameters", "rho0='a'"),
        ("GustoParameters", "beta_fail='0.5'"),
        ("EscpParameters", "time_limit='1'"),
        ("ConvexSolverParameters", "loose_step='x'"),
        ("EscpParameters", "finishes=3"),
    ):
        r = api(f"from escp_drake import {group}\n{group}({kw})")
        probe(f"14 {group}({kw})", last_line(r.stderr), "ValueError" in r.stderr and kw.split("=")[0] in r.stderr)

    # a second run into a live run's folder
    live = tmp / "live"
    first = subprocess.Popen(
        CLI + ["bench", "spacecraft", "--trials", "6", "--methods", "escp", "--out", str(live)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    time.sleep(3.0)
    for flag in ((), ("--resume",), ("--overwrite",)):
        r = cli("bench", "spacecraft", "--trials", "6", "--methods", "escp", "--out", str(live), *flag)
        probe(
            f"16 bench {' '.join(flag) or 'again'} while a run holds --out",
            f"exit {r.returncode}: {last_line(r.stderr)}",
            r.returncode == 2 and f"pid {first.pid}" in r.stderr,
        )
    first.send_signal(signal.SIGTERM)
    first.wait(timeout=120)
    probe("17 SIGTERM to a bench run", f"exit {first.returncode}", first.returncode == 143)

    for junk in ("42", "null", "[1,2]", '{"foo":1}', '{"method": "escp", "trial": "1"}', '{"method": "es'):
        torn = tmp / "torn"
        torn.mkdir(exist_ok=True)
        for name in ("results.jsonl", "results.json", "summary.json", "summary.md", "summary.png"):
            (torn / name).unlink(missing_ok=True)
        settings = {"robot": "spacecraft", "seed": 0, "scene": None, "time_limit": 60.0}
        settings.update(max_iterations=100, init=None)  # what bench's defaults save
        (torn / "settings.json").write_text(json.dumps(settings))
        (torn / "results.jsonl").write_text(junk)
        r = cli("bench", "spacecraft", "--trials", "1", "--methods", "escp", "--out", str(torn), "--resume")
        kept = [json.loads(x) for x in (torn / "results.jsonl").read_text().splitlines()]
        probe(
            f"18 --resume after a results line {junk!r}",
            f"exit {r.returncode}, {len(kept)} records: {last_line(r.stderr)}",
            r.returncode == 0 and "warning" in r.stderr and [k["trial"] for k in kept] == [0],
        )

    import resource

    r = subprocess.run(
        CLI + ["bench", "spacecraft", "--trials", "4", "--methods", "escp", "--out", str(tmp / "full")],
        capture_output=True,
        text=True,
        timeout=600,
        preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (200, 200)),
    )
    probe(
        "19 bench with ulimit -f (a write fails)",
        f"exit {r.returncode}: {last_line(r.stderr)}",
        r.returncode == 2 and "Traceback" not in r.stderr and "1 trials had finished" in r.stderr,
    )

    where = "drake/examples/acrobot/Acrobot.urdf"
    acrobot = api(f"from pydrake.common import FindResourceOrThrow as F\nprint(F({where!r}))")
    for goal in ("nan,1", "inf,1"):
        r = cli("plan", acrobot.stdout.strip(), "--goal-q", goal, "--bounds", "2")
        probe(
            f"20 plan --goal-q {goal}",
            f"exit {r.returncode}: {last_line(r.stderr)}",
            r.returncode == 2 and "--goal-q[0]" in r.stderr and "Failure at" not in r.stderr,
        )
    for args, says in (
        (("--goal-q", "-1,0", "--bounds", "-1"), "--bounds must be finite and > 0"),
        (("--goal-q", "-1,0", "--bounds", "2", "--margin", "nan"), "--margin must be finite"),
        (("--goal-q", "-1,0"), "give --bounds B"),
    ):
        r = cli("plan", acrobot.stdout.strip(), *args)
        probe(
            f"23 plan {' '.join(args)}",
            f"exit {r.returncode}: {last_line(r.stderr)}",
            r.returncode == 2 and says in r.stderr and "velocity_bounds" not in r.stderr,
        )
    for push in ("1e6", "1e300"):
        t = time.perf_counter()
        r = cli("mpc", "spacecraft", "--disturbance", push)
        probe(
            f"24 mpc --disturbance {push}",
            f"exit {r.returncode} in {time.perf_counter() - t:.1f} s: {last_line(r.stderr)}",
            r.returncode == 2 and "--disturbance must be in [0, 20]" in r.stderr,
        )
    t = time.perf_counter()
    r = cli("mpc", "spacecraft", "--html", "/sys/escp_probe.html")
    probe(
        "21 mpc --html on a read-only file system (as root too)",
        f"exit {r.returncode} in {time.perf_counter() - t:.1f} s: {last_line(r.stderr)}",
        r.returncode == 2 and "not writable" in r.stderr,
    )
    r = api(
        "from escp_drake import EscpSolver\nfrom escp_drake.examples import point_mass\n"
        "s = EscpSolver(point_mass(0, num_knots=10))\ns.replan(s.problem.x0, None, time_limit=0)"
    )
    probe("22 replan(time_limit=0)", last_line(r.stderr), "ValueError" in r.stderr and "time_limit" in r.stderr)

    for how, ret in (
        ("more rows", "np.full((K, 3), -1.0), np.zeros((K, 3, N))"),
        ("a (K, N) Jacobian", "np.full((K, 2), -1.0), np.zeros((K, N))"),
        ("K - 1 knots", "np.full((K - 1, 2), -1.0), np.zeros((K - 1, 2, N))"),
    ):
        r = api(
            "import dataclasses\nimport numpy as np\nfrom escp_drake import solve\n"
            "from escp_drake.examples import point_mass\n"
            "class Bad:\n    name = 'bad'\n    num_rows = 2\n"
            f"    def evaluate(self, X):\n        K, N = X.shape\n        return {ret}\n"
            "solve(dataclasses.replace(point_mass(0, num_knots=10), penalties=[Bad()]))"
        )
        probe(
            f"25 a penalty returning {how}",
            last_line(r.stderr),
            "ValueError: problem.penalties[0]" in r.stderr and "expected" in r.stderr,
        )

    # issue 38's defects: nothing non-finite passes, inputs refused before work, no hang
    base = (
        "import numpy as np\n"
        "from escp_drake import examples, solve, EscpParameters\n"
        "from escp_drake.model.trajectory import Trajectory\n"
        "from escp_drake.sim.validation import validate\n"
        "p = examples.torus_arm(seed=3, n=2, num_knots=20, horizon=4.0)\n"
        "r = solve(p, EscpParameters(coarse_start=None))\n"
        "X, U = r.states.copy(), r.controls.copy()\n"
    )
    for what, spoil, expect in (
        ("38.1 a NaN state", "X[10, 0] = np.nan\nt = Trajectory(r.times, X, U, r.cost)", "states[10, 0]"),
        ("38.1 a NaN control", "U[3, 1] = np.nan\nt = Trajectory(r.times, X, U, r.cost)", "controls[3, 1]"),
        ("38.2 a NaN claimed cost", "t = Trajectory(r.times, X, U, float('nan'))", "cost = nan"),
        ("38.2 an infinite claimed cost", "t = Trajectory(r.times, X, U, float('inf'))", "cost = inf"),
    ):
        t0 = time.perf_counter()
        r = api(base + spoil + "\nrep = validate(p, t)\nprint(rep.passed, rep.failures)")
        probe(
            f"{what} fails validation by name",
            f"{last_line(r.stdout)} in {time.perf_counter() - t0:.1f} s",
            r.stdout.startswith("False") and expect in r.stdout,
        )
    r = api(
        "import numpy as np\n"
        "from escp_drake.model.trajectory import Trajectory\n"
        "from escp_drake.robots.drake_models import example_problem\n"
        "from escp_drake.sim.plant_validation import validate_on_plant\n"
        "p, m = example_problem('pendulum', seed=4, num_knots=20)\n"
        "X, U = p.initial_guess\n"
        "rep = validate_on_plant(p, Trajectory(p.times, X, np.full_like(U, 1e12), 0.0), m, 'torque')\n"
        "print(rep.passed, rep.failures)"
    )
    probe(
        "38.7 a diverging plant replay is a failed report naming the time",
        last_line(r.stdout),
        r.stdout.startswith("False") and "diverged" in r.stdout and "at t = " in r.stdout,
    )
    (tmp / "bad.srdf").write_text("not: [xml")
    mbm = ROOT / "tests" / "data" / "mbm" / "problems"
    t0 = time.perf_counter()
    r = cli(
        "bench",
        "mbm",
        "--problems",
        str(mbm),
        "--trials",
        "1",
        "--srdf",
        str(tmp / "bad.srdf"),
        "--out",
        str(tmp / "m"),
    )
    probe(
        "38.3 bench mbm with a bad SRDF stops before any trial",
        f"exit {r.returncode} in {time.perf_counter() - t0:.1f} s: {last_line(r.stderr)}",
        r.returncode == 2 and "srdf" in r.stderr and not (tmp / "m" / "results.jsonl").exists(),
    )
    acrobot = "drake/examples/acrobot/Acrobot.urdf"
    r = api(f"from escp_drake.robots.plant_system import drake_model; print(drake_model({acrobot!r}))")
    model = r.stdout.strip()
    r = cli("plan", model, "--mode", "torque", "--gravity", "1e300,0,0", "--goal-q", "1,1", "--bounds", "5")
    probe(
        "38.5 plan with gravity 1e300",
        f"exit {r.returncode}: {last_line(r.stderr)}",
        r.returncode == 2 and "error:" in r.stderr and "AllFinite" not in r.stderr,
    )
    out = tmp / "resume"
    r = cli("bench", "spacecraft", "--trials", "2", "--methods", "escp", "--out", str(out))
    if r.returncode == 0:
        text = (out / "results.jsonl").read_text().splitlines()
        text[1] = '{"method": "escp", "trial": 1}'
        (out / "results.jsonl").write_text("\n".join(text) + "\n")
        r = cli("bench", "spacecraft", "--trials", "2", "--methods", "escp", "--out", str(out), "--resume")
    probe(
        "38.8 --resume after a hand-edited record",
        f"exit {r.returncode}: {last_line(r.stderr) or last_line(r.stdout)}",
        r.returncode == 0 and "not a whole trial record" in r.stderr and lines(out / "results.jsonl") == 2,
    )

    if "--wheel" in sys.argv:
        wheels, venv = tmp / "wheels", tmp / "venv"
        subprocess.run(
            [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(wheels), str(ROOT)], check=True
        )
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run([str(venv / "bin" / "pip"), "install", "-q", *map(str, wheels.glob("*.whl"))], check=True)
        r = subprocess.run(
            [str(venv / "bin" / "escp-drake"), "demo"], capture_output=True, text=True, cwd="/", timeout=600
        )
        probe("15 escp-drake demo from a wheel, in /", f"exit {r.returncode}", r.returncode == 0)

    defects = sum(not ok for _, _, ok in rows)
    print(f"\n{len(rows)} probes: {len(rows) - defects} clear, {defects} defects")
    return 1 if defects else 0


if __name__ == "__main__":
    sys.exit(main())
