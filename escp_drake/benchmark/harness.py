"""Run methods on seeded instances, each trial in a process of its own, validate every answer, and summarise.

Metric definitions (the same for every method):
- dynamics_error: max over knots of the residual of the method's own discrete dynamics;
- manifold_error: max over knots of |E(x)| of the returned (embedded) trajectory;
- cost: escp's cost functional, the integral of u' R u, on the returned input as the method holds
  it: sum_k h_k u_k' R u_k for held controls (escp's own discrete cost), the exact integral of a
  first-order hold for a collocation method (model/cost.py);
- sim_cost, sim_manifold_error, knot_deviation, min_signed_distance, goal_error: from the Drake
  Simulator validation of the returned input from x0, held as the method holds it: on the
  embedded equations' diagram with the robot's SceneGraph (escp_drake/sim/validation.py), or for
  the torque-driven robots on the MultibodyPlant itself (escp_drake/sim/plant_validation.py),
  that replay ending at its first collision;
- control_violation: how far the method's controls leave the control set U (sim/validation.py);
- success: the method reports convergence, the validation passes (which includes a minimum
  signed distance >= 0 along the simulated trajectory, the goal within tolerance and the
  controls in U).
A method that raises or exceeds the per-trial time limit is a failure with its status recorded
("error", "timeout"); a trial whose process dies is "crashed" with the signal named and no time;
a reported convergence that the validation rejects is a false success.
Trial i of a run with seed S uses instance seed S * 1000 + i, whatever --jobs is.
"""

from __future__ import annotations

import itertools
import json
import os
import sys
import threading
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from .instances import (  # noqa: F401 (Instance, make_instance and the names re-exported)
    INITIALIZATIONS,
    ROBOT_KINDS,
    Instance,
    check_robot_and_guess,
    make_instance,
)
from ..model.cost import control_energy
from ..model.trajectory import Trajectory
from ..scp.parameters import EscpParameters, GustoParameters

RECORD_FIELDS = (
    "method",
    "trial",
    "seed",
    "status",
    "success",
    "iterations",
    "cost",
    "sim_cost",
    "dynamics_error",
    "manifold_error",
    "sim_manifold_error",
    "knot_deviation",
    "min_signed_distance",
    "goal_error",
    "control_violation",
    "solve_time_s",
    "finished_by",
    "dual_agreement",
    "message",
)


def run_trial(
    robot_kind: str,
    method: str,
    trial: int,
    seed: int,
    scene: Optional[str],
    time_limit: float,
    max_iterations: int,
    grace: float = 60.0,
    init: Optional[str] = None,
) -> dict:
    """One (method, instance) record; never raises, never hangs.

    The trial runs in a child process that is killed past twice the time limit plus a grace for
    building the problem and validating the answer (SNOPT and IPOPT do not always keep to
    their own time options); it is then a failure with status "timeout".
    """
    import multiprocessing as mp
    import signal

    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(
        target=_trial_in_child, args=(child, robot_kind, method, trial, seed, scene, time_limit, max_iterations, init)
    )
    proc.start()
    with _LIVE_LOCK:
        _LIVE.add(proc)
    child.close()
    deadline = 2.0 * time_limit + grace
    record, timed_out = None, False
    try:
        if parent.poll(deadline):
            try:
                record = parent.recv()
            except EOFError:  # the process died: nothing was sent
                record = None
        else:
            timed_out = True
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join()
        with _LIVE_LOCK:
            _LIVE.discard(proc)
    if record is None:
        if timed_out:
            return crashed_record(method, trial, seed, f"no answer within {deadline:.0f} s", "timeout", deadline)
        # died by itself: a signal (an out-of-memory kill, a user's kill) or an exit; no time to report
        code = proc.exitcode
        how = (
            f"killed by signal {signal.Signals(-code).name}"
            if code is not None and code < 0
            else f"exited with code {code}"
        )
        return crashed_record(method, trial, seed, f"the trial process {how} before it answered")
    return record


def crashed_record(
    method: str, trial: int, seed: int, message: str, status: str = "crashed", elapsed: Optional[float] = None
) -> dict:
    """The record of a trial that gave no answer: a failure with ``status`` and ``message``."""
    record = {k: None for k in RECORD_FIELDS}
    record.update(
        method=method, trial=trial, seed=seed, success=False, status=status, message=message, solve_time_s=elapsed
    )
    return record


_LIVE: set = set()  # the trials' processes now running, killed on an interrupt (run_benchmark)
_LIVE_LOCK = threading.Lock()


def _trial_in_child(conn, *args) -> None:
    _die_with_parent()
    conn.send(_run_trial(*args))
    conn.close()


def _die_with_parent() -> None:
    """Linux: this process is killed when the one that forked it dies (a runner killed by SIGKILL,
    a Ray worker lost), so that no trial outlives the run it belongs to."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, 9)
    except OSError:  # no libc of that name: the trial still runs, only without the guard
        pass


def _run_trial(
    robot_kind: str,
    method: str,
    trial: int,
    seed: int,
    scene: Optional[str],
    time_limit: float,
    max_iterations: int,
    init: Optional[str] = None,
) -> dict:
    from .methods import METHODS

    record = {k: None for k in RECORD_FIELDS}
    record.update(method=method, trial=trial, seed=seed, success=False)
    try:
        built = time.perf_counter()
        instance = make_instance(robot_kind, seed, scene, init)
        if robot_kind == "mbm":  # the model, the scene and the planned guess: part of MBM's time to answer
            record["build_time_s"] = time.perf_counter() - built
        params = EscpParameters(gusto=GustoParameters(max_iterations=max_iterations), time_limit=time_limit)
        out = METHODS[method](instance, params)
        p = instance.problem
        record.update(
            status=out.status,
            iterations=out.iterations,
            solve_time_s=out.solve_time,
            dynamics_error=out.dynamics_error,
            manifold_error=p.system.manifold_error(out.states),
            cost=control_energy(p.steps, out.controls, p.cost_R, out.hold),
            message=out.message,
            finished_by=out.finished_by or None,
            dual_agreement=out.dual_agreement,
        )
        answer = Trajectory(out.times, out.states, out.controls, record["cost"])
        report = validate_instance(instance, answer, out.hold)
        record.update(
            # a replay stopped at its collision has no cost and never reached the goal: None (strict JSON)
            sim_cost=_finite_or_none(report.sim_cost),
            sim_manifold_error=report.sim_manifold_error,
            knot_deviation=report.knot_deviation,
            min_signed_distance=report.min_signed_distance,
            goal_error=_finite_or_none(report.goal_error),
            control_violation=report.control_violation,
            success=bool(out.converged and report.passed),
        )
        if report.failures:
            record["message"] = (record["message"] or "") + " | validation: " + "; ".join(report.failures)
    except Exception as exc:  # a failing method is a recorded failure, never the end of the benchmark
        record.update(status="error", message=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc(limit=3))
    return record


def _finite_or_none(x: Optional[float]) -> Optional[float]:
    return None if x is None or not np.isfinite(x) else float(x)


def validate_instance(instance: Instance, result, hold: str = "zoh"):
    """The Simulator's validation of ``result`` (times, states, controls, cost) on ``instance``: on the
    plant itself for a robot that is a MultibodyPlant in torque mode (the swing-ups, the torque-driven
    arm), on the embedded equations' diagram otherwise; ``hold`` as the method holds its input."""
    from ..robots.plant_system import PlantModel

    if isinstance(instance.robot, PlantModel):
        from ..sim.plant_validation import validate_on_plant

        return validate_on_plant(instance.problem, result, instance.robot, instance.plant_mode, hold=hold)
    if hold != "zoh":
        raise ValueError(f"hold {hold!r}: the embedded equations' diagram replays held controls only")
    from ..sim.validation import validate

    return validate(instance.problem, result, instance.robot)


class Interrupted(Exception):
    """The run was interrupted (SIGINT, or SIGTERM as the CLI handles it); ``records`` are the trials
    that finished."""

    def __init__(self, records: list[dict]):
        super().__init__(f"interrupted after {len(records)} finished trials")
        self.records = records


class WriteFailed(Exception):
    """A record could not be written to the stream (``path``): the run stopped at once; ``records``
    are the trials that finished, the last of them perhaps not in the file."""

    def __init__(self, path: Path, error: OSError, records: list[dict]):
        super().__init__(f"writing {path} failed: {error.strerror or error}")
        self.path, self.error, self.records = path, error, records


def run_benchmark(
    robot_kind: str,
    trials: int,
    seed: int,
    methods: Sequence[str],
    jobs: int = 1,
    scene: Optional[str] = None,
    time_limit: float = 60.0,
    max_iterations: int = 100,
    progress: bool = True,
    grace: float = 60.0,
    init: Optional[str] = None,
    stream: Optional[os.PathLike] = None,
    done: Sequence[dict] = (),
    runner=None,
    mbm=None,
) -> list[dict]:
    """Every (method, trial), each in a process of its own (run_trial), ``jobs`` at a time.

    ``runner``: where the trials run: None for processes forked here, or a
    :class:`escp_drake.benchmark.ray_runner.RayTrials` for Ray tasks on its cluster (``jobs``
    is then the number of tasks in flight). The records are the same either way, times aside.

    ``mbm``: for ``robot_kind`` "mbm", the :class:`escp_drake.benchmark.mbm.MbmSource` of the run:
    its trials are the first ``trials`` problems of each scene (``seed`` unused), and each record
    names its ``scene`` and ``problem``.

    ``stream``: a JSON-lines file each record is appended to (and flushed) as it finishes, so that
    an interrupted run keeps what it finished. ``done``: records of an earlier run with the same
    settings; their (method, trial) pairs are not run again and they are part of the result.
    On SIGINT the running trials are killed and :class:`Interrupted` carries the finished records;
    when a record cannot be written the same happens and :class:`WriteFailed` carries them.
    The trials' processes are forked from threads of this process: a trial process that dies is
    that trial's failure ("crashed"), never the run's.
    """
    from .methods import METHODS

    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ValueError(f"--methods: unknown {unknown}; known: {sorted(METHODS)}")
    if trials < 1:
        raise ValueError(f"--trials must be >= 1, got {trials}")
    if jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {jobs}")
    check_robot_and_guess(robot_kind, init)
    finished = {(r["method"], r["trial"]) for r in done}
    named: dict = {}  # trial -> (scene, problem), for MBM's records
    if robot_kind == "mbm":
        from .mbm import list_problems

        if mbm is None:
            raise ValueError("robot 'mbm' needs its problems (--problems DIR)")
        problems = list_problems(mbm.problems, trials)
        named = {i: (p.scene, p.index) for i, p in enumerate(problems)}
        count = len(problems)
        tasks = (
            (robot_kind, m, i, i, (mbm, p), time_limit, max_iterations, grace, init)
            for i, p in enumerate(problems)
            for m in methods
            if (m, i) not in finished
        )
    else:
        count = trials
        tasks = (  # made as they are submitted: a million trials start at once
            (robot_kind, m, i, seed * 1000 + i, scene, time_limit, max_iterations, grace, init)
            for i in range(trials)
            for m in methods
            if (m, i) not in finished
        )
    records: list[dict] = [r for r in done if r["method"] in methods and r["trial"] < count]
    total = count * len(methods)
    start = time.perf_counter()
    sink = open(stream, "a") if stream is not None else None

    def keep(record: dict) -> None:
        if record["trial"] in named:
            record["scene"], record["problem"] = named[record["trial"]]
        records.append(record)
        if sink is not None:
            try:
                sink.write(json.dumps(record, default=float) + "\n")
                sink.flush()
            except OSError as exc:  # a full disk, a file-size limit: stop, not run on unrecorded
                raise WriteFailed(Path(stream), exc, records) from None
        if progress:
            n = len(records)
            bar = "#" * int(30 * n / max(total, 1))
            print(
                f"\r[{bar:<30s}] {n}/{total} trials  {time.perf_counter() - start:.0f} s",
                end="",
                file=sys.stderr,
                flush=True,
            )

    pool = ThreadPoolExecutor(max_workers=jobs)
    pending = iter(tasks)
    running: set = set()

    def submit(n: int) -> None:
        # a few trials ahead of the workers, not every trial up front: a long run starts at once and stops at once
        for t in itertools.islice(pending, n):
            running.add(pool.submit(run_trial if runner is None else runner.run, *t))

    def stop() -> None:
        for f in running:
            f.cancel()
        with _LIVE_LOCK:
            for proc in list(_LIVE):
                proc.kill()
        if runner is not None:
            runner.cancel()
        pool.shutdown(wait=True, cancel_futures=True)
        if sink is not None:
            try:
                sink.close()
            except OSError:  # closing flushes what may have failed to write: that failure is reported
                pass
        if progress:
            print(file=sys.stderr)
        records.sort(key=lambda r: (r["trial"], list(methods).index(r["method"])))

    try:
        submit(2 * jobs)
        while running:
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for fut in finished:
                running.discard(fut)
                keep(fut.result())
            submit(len(finished))
    except KeyboardInterrupt:
        stop()
        raise Interrupted(records) from None
    except WriteFailed:
        stop()
        raise
    pool.shutdown(wait=True)
    if sink is not None:
        sink.close()
    if progress:
        print(file=sys.stderr)
    records.sort(key=lambda r: (r["trial"], list(methods).index(r["method"])))
    return records


def _stats(values):
    v = np.array([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"mean": None, "median": None, "p90": None}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "p90": float(np.percentile(v, 90))}


def _finite_time(t) -> bool:
    return t is not None and bool(np.isfinite(t))


def summarize(records: list[dict], methods: Sequence[str]) -> dict:
    """Per method: success rate, error statistics, cost normalised to the worst method (Table I),
    wall times (median, 90th percentile, normalised), mean iterations, and escp against each method
    instance by instance: cost wins, the median ratio of times, and on how many escp is the cheapest."""
    per = {}
    for m in methods:
        rs = [r for r in records if r["method"] == m]
        ok = [r for r in rs if r["success"]]
        per[m] = {
            "trials": len(rs),
            "successes": len(ok),
            "success_rate": len(ok) / max(1, len(rs)),
            # reported converged, but the Simulator's validation failed: an answer a user would trust wrongly
            "false_successes": sum(r.get("status") == "converged" and not r["success"] for r in rs),
            "dynamics_error": _stats([r["dynamics_error"] for r in rs]),
            "manifold_error": _stats([r["manifold_error"] for r in rs]),
            "sim_manifold_error": _stats([r["sim_manifold_error"] for r in rs]),
            "cost": _stats([r["cost"] for r in ok]),
            "solve_time_s": _stats([r["solve_time_s"] for r in rs]),
            "iterations": _stats([r["iterations"] for r in rs]),
        }
    worst_cost = max((v["cost"]["mean"] for v in per.values() if v["cost"]["mean"] is not None), default=None)
    worst_time = max(
        (v["solve_time_s"]["median"] for v in per.values() if v["solve_time_s"]["median"] is not None), default=None
    )
    for v in per.values():
        v["cost_normalized"] = (
            None if worst_cost in (None, 0) or v["cost"]["mean"] is None else v["cost"]["mean"] / worst_cost
        )
        v["time_normalized"] = (
            None if not worst_time or v["solve_time_s"]["median"] is None else v["solve_time_s"]["median"] / worst_time
        )
    # escp against each other method, instance by instance: its cost on the instances both solve,
    # and each method's time over escp's on the instances both ran (a median of ratios is not moved
    # by where a gap in the distribution of times falls, as the median of times can be)
    wins, times, lowest = {}, {}, None
    if "escp" in methods:
        by = {(r["method"], r["trial"]): r for r in records}
        trials = sorted({r["trial"] for r in records})
        for m in methods:
            if m == "escp":
                continue
            both = [t for t in trials if by.get(("escp", t), {}).get("success") and by.get((m, t), {}).get("success")]
            le = sum(by[("escp", t)]["cost"] <= by[(m, t)]["cost"] * (1 + 1e-6) for t in both)
            wins[m] = {"both_solved": len(both), "escp_cost_not_higher": le}
            # a trial that raised or whose process died has no time (None)
            ran = [t for t in trials if all(_finite_time(by.get((k, t), {}).get("solve_time_s")) for k in ("escp", m))]
            ratios = [by[(m, t)]["solve_time_s"] / max(by[("escp", t)]["solve_time_s"], 1e-12) for t in ran]
            times[m] = {
                "both_ran": len(ran),
                "median_time_ratio": float(np.median(ratios)) if ratios else None,
                "escp_faster": sum(r > 1.0 for r in ratios),
            }
        solved = [t for t in trials if by.get(("escp", t), {}).get("success")]
        lowest = {
            "escp_solved": len(solved),
            "lowest": sum(
                all(
                    by[("escp", t)]["cost"] <= by[(m, t)]["cost"] * (1 + 1e-6)
                    for m in methods
                    if m != "escp" and by.get((m, t), {}).get("success")
                )
                for t in solved
            ),
        }
    out = {"methods": per, "escp_cost_vs": wins, "escp_time_vs": times, "escp_cost_lowest": lowest}
    scenes = sorted({r["scene"] for r in records if r.get("scene") is not None})
    if scenes:  # MBM's records name their scene: the figures per scene and method too
        out["scenes"] = {
            scene: {
                m: _scene_stats([r for r in records if r.get("scene") == scene and r["method"] == m]) for m in methods
            }
            for scene in scenes
        }
    if "escp-shooting" in methods and ("escp" in methods or "escp-plain" in methods):
        out["shooting"] = _shooting_table(records)
    return out


def _scene_stats(rs: list[dict]) -> dict:
    times = np.array([r["solve_time_s"] for r in rs if _finite_time(r["solve_time_s"])], dtype=float)
    totals = np.array(
        [
            r["solve_time_s"] + r["build_time_s"]
            for r in rs
            if _finite_time(r["solve_time_s"]) and r.get("build_time_s")
        ],
        dtype=float,
    )
    ok = [r for r in rs if r["success"]]
    pct = lambda values, q: float(np.percentile(values, q)) if values.size else None
    return {
        "trials": len(rs),
        "successes": len(ok),
        "false_successes": sum(r.get("status") == "converged" and not r["success"] for r in rs),
        "time_median_s": pct(times, 50),
        "time_p90_s": pct(times, 90),
        # with the building of the problem: the model, the scene and the planned guess
        "total_median_s": pct(totals, 50),
        "total_p90_s": pct(totals, 90),
        "cost_mean": float(np.mean([r["cost"] for r in ok])) if ok else None,
    }


def _shooting_table(records: list[dict]) -> dict:
    """The paper's Table II: escp-shooting against escp (and against escp-plain, GuSTO alone,
    when it ran), on all trials and on the ones both solve."""
    by = {(r["method"], r["trial"]): r for r in records}
    trials = sorted({r["trial"] for r in records})
    present = [m for m in ("escp-plain", "escp", "escp-shooting") if any(k[0] == m for k in by)]
    table = {"rows": present}
    for m in present:
        rs = [by[(m, t)] for t in trials if (m, t) in by]
        ok = [r for r in rs if r["success"]]
        table[m] = {
            "trials": len(rs),
            "success_rate": len(ok) / max(1, len(rs)),
            "mean_scp_iterations": _stats([r["iterations"] for r in rs])["mean"],
            "mean_cost": _stats([r["cost"] for r in ok])["mean"],
            "median_wall_time_s": _stats([r["solve_time_s"] for r in rs])["median"],
            "finished_by": {f: sum(1 for r in rs if r.get("finished_by") == f) for f in ("scp", "newton", "shooting")},
        }
    sh = [by[("escp-shooting", t)] for t in trials if ("escp-shooting", t) in by]
    table["escp-shooting"]["median_dual_agreement"] = _stats([r.get("dual_agreement") for r in sh])["median"]
    for base in [b for b in ("escp", "escp-plain") if b in present]:
        both = [
            t
            for t in trials
            if by.get((base, t), {}).get("success") and by.get(("escp-shooting", t), {}).get("success")
        ]
        it_b = _stats([by[(base, t)]["iterations"] for t in both])["mean"]
        it_s = _stats([by[("escp-shooting", t)]["iterations"] for t in both])["mean"]
        tm_b = _stats([by[(base, t)]["solve_time_s"] for t in both])["median"]
        tm_s = _stats([by[("escp-shooting", t)]["solve_time_s"] for t in both])["median"]
        table["vs_" + base] = {
            "both_solved": len(both),
            "shooting_cost_not_higher": sum(
                by[("escp-shooting", t)]["cost"] <= by[(base, t)]["cost"] * (1 + 1e-9) for t in both
            ),
            "iteration_ratio": None if not it_b or it_s is None else it_s / it_b,
            "wall_time_ratio": None if not tm_b or tm_s is None else tm_s / tm_b,
        }
    return table


def _fmt(x, spec):
    return "n/a" if x is None else format(x, spec)


def summary_markdown(summary: dict, robot_kind: str, command: str) -> str:
    lines = [
        f"# Benchmark: {robot_kind}",
        "",
        f"Command: `{command}`",
        "",
        "| method | success | dynamics error (median) | manifold error (median) | sim. manifold error (median) | "
        "cost (mean, normalised) | wall time median / p90 (s) | time (normalised) | iterations (mean) | "
        "false successes |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m, v in summary["methods"].items():
        lines.append(
            f"| {m} | {v['successes']}/{v['trials']} | {_fmt(v['dynamics_error']['median'], '.1e')} | "
            f"{_fmt(v['manifold_error']['median'], '.1e')} | {_fmt(v['sim_manifold_error']['median'], '.1e')} | "
            f"{_fmt(v['cost']['mean'], '.4g')} ({_fmt(v['cost_normalized'], '.3f')}) | "
            f"{_fmt(v['solve_time_s']['median'], '.3f')} / {_fmt(v['solve_time_s']['p90'], '.3f')} | "
            f"{_fmt(v['time_normalized'], '.3f')} | {_fmt(v['iterations']['mean'], '.1f')} | "
            f"{v.get('false_successes', 0)} |"
        )
    if summary["escp_cost_vs"]:
        lines += [
            "",
            "escp against each method, instance by instance (cost on the instances both solve, "
            "the method's time over escp's on the instances both ran):",
            "",
        ]
        for m, w in summary["escp_cost_vs"].items():
            t = summary.get("escp_time_vs", {}).get(m)
            timing = (
                ""
                if not t
                else (
                    f"; time {_fmt(t['median_time_ratio'], '.3f')} x escp's (median), "
                    f"escp faster on {t['escp_faster']} of {t['both_ran']}"
                )
            )
            lines.append(f"- {m}: escp's cost not higher on {w['escp_cost_not_higher']} of {w['both_solved']}{timing}")
        low = summary.get("escp_cost_lowest")
        if low:
            lines += [
                "",
                f"escp's cost is the lowest of all methods' (to 1e-6) on {low['lowest']} of the "
                f"{low['escp_solved']} instances it solves.",
            ]
    sh = summary.get("shooting")
    if sh:
        lines += [
            "",
            "Shooting (the paper's Table II):",
            "",
            "| method | mean SCP iterations | mean cost | median wall time (s) | success | finished by "
            "| dual agreement (median) |",
            "|---|---|---|---|---|---|---|",
        ]
        for m in sh["rows"]:
            v = sh[m]
            fin = ", ".join(f"{f} {n}" for f, n in v["finished_by"].items() if n)
            agree = _fmt(v.get("median_dual_agreement"), ".1e") if m == "escp-shooting" else "-"
            lines.append(
                f"| {m} | {_fmt(v['mean_scp_iterations'], '.2f')} | {_fmt(v['mean_cost'], '.5g')} | "
                f"{_fmt(v['median_wall_time_s'], '.3f')} | {v['success_rate']:.0%} | {fin} | {agree} |"
            )
        for base in ("escp", "escp-plain"):
            w = sh.get("vs_" + base)
            if w:
                lines += [
                    "",
                    f"Against {base}, on the {w['both_solved']} instances both solve: escp-shooting's cost is not "
                    f"higher on {w['shooting_cost_not_higher']}; "
                    f"SCP iterations ratio {_fmt(w['iteration_ratio'], '.2f')}; "
                    f"median wall-time ratio {_fmt(w['wall_time_ratio'], '.2f')}.",
                ]
    if summary.get("scenes"):
        lines += [
            "",
            "Per scene:",
            "",
            "| scene | method | success | false successes | solve time median / p90 (s) | "
            "with the guess median / p90 (s) | cost (mean) |",
            "|---|---|---|---|---|---|---|",
        ]
        for scene, by_method in summary["scenes"].items():
            for m, v in by_method.items():
                lines.append(
                    f"| {scene} | {m} | {v['successes']}/{v['trials']} | {v['false_successes']} | "
                    f"{_fmt(v['time_median_s'], '.3f')} / {_fmt(v['time_p90_s'], '.3f')} | "
                    f"{_fmt(v['total_median_s'], '.3f')} / {_fmt(v['total_p90_s'], '.3f')} | "
                    f"{_fmt(v['cost_mean'], '.4g')} |"
                )
    return "\n".join(lines) + "\n"


def write_outputs(records: list[dict], summary: dict, out: os.PathLike, robot_kind: str, command: str) -> list[Path]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "results.json", out / "summary.json", out / "summary.md", out / "summary.png"]
    paths[0].write_text(json.dumps(records, indent=1, default=float))
    paths[1].write_text(json.dumps(summary, indent=1, default=float))
    paths[2].write_text(summary_markdown(summary, robot_kind, command))
    _plot(records, summary, paths[3], robot_kind)
    return paths


def _plot(records, summary, path: Path, robot_kind: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(summary["methods"])
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.5))
    costs = [[r["cost"] for r in records if r["method"] == m and r["success"]] for m in methods]
    times = [
        [r["solve_time_s"] for r in records if r["method"] == m and r["solve_time_s"] is not None] for m in methods
    ]
    for ax, data, title in ((axes[0], costs, "cost (successful trials)"), (axes[1], times, "wall time (s)")):
        ax.boxplot([d if d else [np.nan] for d in data])
        ax.set_xticks(range(1, len(methods) + 1), methods, rotation=30, ha="right")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    for m in methods:
        e = [max(r["manifold_error"], 1e-17) for r in records if r["method"] == m and r["manifold_error"] is not None]
        if e:
            axes[2].hist(np.log10(e), bins=20, alpha=0.5, label=m)
    axes[2].set_title("log10 manifold error")
    axes[2].legend(fontsize=8)
    fig.suptitle(f"{robot_kind}: {len({r['trial'] for r in records})} trials")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
