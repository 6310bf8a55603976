"""Nothing lost, nothing misreported: the bench under interrupts and kills, arguments and paths
checked before any work, bad input named, a user's terms in the program honoured."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import escp_drake as ed
from escp_drake import EscpParameters, EscpSolver, solve
from escp_drake.cli import main

CLI = [sys.executable, "-m", "escp_drake"]


def _lines(path: Path) -> int:
    return len(path.read_text().splitlines()) if path.exists() else 0


def _wait_for(predicate, timeout: float = 120.0) -> None:
    end = time.time() + timeout
    while time.time() < end:
        if predicate():
            return
        time.sleep(0.2)
    raise AssertionError("timed out")


def test_an_unwritable_out_is_refused_before_the_first_trial(tmp_path, capsys):
    (tmp_path / "F").write_text("a file")
    start = time.perf_counter()
    assert (
        main(["bench", "spacecraft", "--trials", "2", "--methods", "escp", "--out", str(tmp_path / "F" / "sub")]) == 2
    )
    assert "--out" in capsys.readouterr().err
    assert time.perf_counter() - start < 5.0  # no trial ran


def test_a_second_run_into_the_same_out_is_refused_unless_resumed_or_overwritten(tmp_path, capsys):
    out = str(tmp_path / "o")
    args = ["bench", "spacecraft", "--trials", "1", "--methods", "escp", "--out", out]
    assert main(args) == 0
    assert main(args) == 2 and "--resume" in capsys.readouterr().err
    assert main(args + ["--overwrite"]) == 0
    assert _lines(Path(out) / "results.jsonl") == 1
    assert main(["bench", "spacecraft", "--trials", "2", "--methods", "escp", "--out", out, "--resume"]) == 0
    assert _lines(Path(out) / "results.jsonl") == 2  # the finished trial kept, one more run
    assert (
        main(["bench", "spacecraft", "--trials", "2", "--seed", "3", "--methods", "escp", "--out", out, "--resume"])
        == 2
    )


@pytest.mark.slow
def test_sigint_keeps_the_finished_trials_and_resume_completes_the_run(tmp_path):
    out = tmp_path / "run"
    cmd = CLI + ["bench", "spacecraft", "--trials", "12", "--methods", "escp", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for(lambda: _lines(out / "results.jsonl") >= 2)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    kept = _lines(out / "results.jsonl")
    assert 2 <= kept < 12 and "interrupted" in stderr
    assert (out / "summary.md").exists() and json.loads((out / "results.json").read_text())
    done = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    records = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert sorted(r["trial"] for r in records) == list(range(12))  # nothing run twice, nothing lost


@pytest.mark.slow
def test_a_killed_trial_is_recorded_as_crashed_and_the_run_goes_on(tmp_path):
    out = tmp_path / "kill"
    cmd = CLI + ["bench", "spacecraft", "--trials", "4", "--methods", "escp", "--jobs", "2", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def children():
        r = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True)
        return [int(p) for p in r.stdout.split()]

    _wait_for(lambda: bool(children()))
    os.kill(children()[0], signal.SIGKILL)
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    records = json.loads((out / "results.json").read_text())
    assert len(records) == 4
    crashed = [r for r in records if r["status"] == "crashed"]
    assert len(crashed) == 1 and "SIGKILL" in crashed[0]["message"] and crashed[0]["solve_time_s"] is None
    assert sum(r["success"] for r in records) == 3


@pytest.mark.parametrize("methods", ["", ","])
def test_no_method_is_exit_2(tmp_path, capsys, methods):
    assert main(["bench", "spacecraft", "--trials", "1", "--methods", methods, "--out", str(tmp_path / "m")]) == 2
    assert "--methods" in capsys.readouterr().err


@pytest.mark.parametrize(
    "args",
    [
        ["--time-limit", "0"],
        ["--max-iterations", "0"],
        ["--seed", "-1"],
        ["--scene", "nowhere"],
        ["--trials", "0"],
        ["--jobs", "0"],
        ["--time-limit", "1e300"],
        ["--methods", "escp,escp-plain,escp"],
    ],
)
def test_bench_arguments_are_checked_before_the_first_trial(tmp_path, capsys, args):
    start = time.perf_counter()
    assert main(["bench", "spacecraft", "--methods", "escp", "--out", str(tmp_path / "b")] + args) == 2
    assert args[0] in capsys.readouterr().err
    assert time.perf_counter() - start < 5.0
    assert not (tmp_path / "b" / "results.jsonl").exists()


def test_bad_scene_files_are_clear_errors(tmp_path, capsys):
    listed = tmp_path / "list.json"
    listed.write_text("[1, 2]")
    folder = tmp_path / "x.json"
    folder.mkdir()
    closed = tmp_path / "closed.json"  # every configuration of the arm in collision
    closed.write_text(json.dumps({"obstacle_spheres": [{"center": [0, 0, 0.5], "radius": 3.0}]}))
    for path in (listed, folder, closed):
        assert main(["demo", "manipulator", "--scene", str(path)]) == 2
        assert "error:" in capsys.readouterr().err


def test_unwritable_html_and_plots_paths_fail_before_the_solve(tmp_path, capsys):
    (tmp_path / "F").write_text("a file")
    for option in ("--html", "--plots"):
        start = time.perf_counter()
        assert main(["demo", "manipulator", option, str(tmp_path / "F" / "out")]) == 2
        assert option in capsys.readouterr().err
        assert time.perf_counter() - start < 3.0  # before the problem was even built


@pytest.mark.slow
@pytest.mark.parametrize("example", ["torus", "double-integrator", "attitude", "manipulator", "spacecraft", "unicycle"])
@pytest.mark.parametrize("solver", ["clarabel", "osqp"])
def test_every_documented_demo_option_runs_or_is_refused_clearly(capsys, example, solver):
    code = main(["demo", example, "--solver", solver])
    out, err = capsys.readouterr()
    balls = example in ("attitude", "spacecraft")  # a control set with Euclidean balls: QPs cannot hold it
    if solver == "osqp" and balls:
        assert code == 2 and "clarabel" in err
    else:  # it runs; the quadratic trust region OSQP needs may not converge in the iterations given (exit 1)
        assert code in (0, 1), out + err
        assert "validation" in out
        if "status            converged" in out:
            assert code == 0 and "validation        passed" in out


@pytest.mark.parametrize("example", ["torus", "double-integrator", "attitude"])
def test_the_shooting_option_runs(capsys, example):
    assert main(["demo", example, "--shooting"]) in (0, 1)  # a failing shooting falls back to SCP
    assert "status" in capsys.readouterr().out


def test_a_dynamics_of_the_wrong_length_is_refused_when_the_problem_is_made():
    system = ed.EmbeddedSystem(
        "short", 3, 1, lambda x, u: np.array([u[0]]), lambda X: np.zeros(np.shape(X)[:-1] + (0,)), ed.ControlSet(dim=1)
    )
    with pytest.raises(ValueError, match=r"returned shape \(1,\), expected \(3,\)"):
        ed.Problem(system, 1.0, 5, np.zeros(3), [ed.PointwiseConstraint(1.0, matrix=np.eye(3), offset=np.ones(3))])


def test_a_guess_off_the_manifold_is_refused_naming_its_first_knot():
    from escp_drake.systems.unicycle import pose, unicycle_problem

    with pytest.raises(ValueError, match=r"knot 0 is off the manifold"):
        unicycle_problem(
            pose(0, 0, 0), pose(2, 0, 0), num_knots=10, initial_guess=(np.full((10, 4), 5.0), np.zeros((9, 2)))
        )


@pytest.mark.parametrize(
    "group, kwargs, field",
    [
        (None, {"time_limit": True}, "time_limit"),
        ("gusto", {"trust_region_tolerance": True}, "gusto.trust_region_tolerance"),
        (None, {"verbose": "yes"}, "verbose"),
        ("gusto", {"rho0": "0.1"}, "gusto.rho0"),
        ("gusto", {"rho1": "a"}, "gusto.rho1"),
        ("gusto", {"beta_fail": "0.5"}, "gusto.beta_fail"),
        (None, {"time_limit": "1"}, "time_limit"),
        ("gusto", {"step_tolerance": "1e-6"}, "gusto.step_tolerance"),
        ("convex", {"loose_step": "0.05"}, "convex.loose_step"),
        ("convex", {"options": [1]}, "convex.options"),
        ("convex", {"screen_controls": 0}, "convex.screen_controls"),
    ],
)
def test_parameter_types_are_named(group, kwargs, field):
    from escp_drake import ConvexSolverParameters, GustoParameters

    make = {None: EscpParameters, "gusto": GustoParameters, "convex": ConvexSolverParameters}[group]
    with pytest.raises(ValueError, match=rf"parameters\.{field}"):
        make(**kwargs)


def test_terms_added_to_the_program_hold_and_the_phases_that_cannot_see_them_are_off():
    from escp_drake.benchmark.instances import make_instance

    problem = make_instance("spacecraft", 3).problem
    free = solve(problem)
    solver = EscpSolver(problem)
    k = problem.num_knots // 2
    bound = free.states[k, 2] - 0.1  # the free answer violates it
    # one term through the solver, which returns its binding, and one on the program directly
    binding = solver.AddConstraint(solver.builder.X[k, 2] <= bound)
    assert [v.get_id() for v in binding.variables()] == [solver.builder.X[k, 2].get_id()]
    solver.prog.AddLinearCost(np.full(3, 1e-3), 0.0, solver.builder.U[0, :3])
    assert solver.user_terms() == 2
    result = solver.solve()
    assert result.converged, result.message
    assert result.states[k, 2] <= bound + 1e-7
    assert result.finished_by == "scp" and result.coarse is None
    assert "terms added by the user" in result.message and "without the user's costs" in result.message
    # the solve's own choice of phases leaves the user's parameters as they were
    assert solver.params.coarse_start is not None and solver.params.finishes
    # a mis-shaped term is Drake's refusal as a ValueError, never its SystemExit
    from pydrake.solvers import LinearConstraint

    with pytest.raises(ValueError, match="AddConstraint: Drake refused the term"):
        solver.AddConstraint(LinearConstraint(np.ones((2, 3)), np.zeros(2), np.ones(2)), solver.builder.X[k, :4])


def test_the_models_ship_inside_the_package():
    from escp_drake.robots.scene import MODELS_DIR, scene_names

    assert Path(MODELS_DIR).resolve().is_relative_to(Path(ed.__file__).resolve().parent)
    assert {"table_shelves", "iss_module", "unicycle_field"} <= set(scene_names())
    assert (Path(MODELS_DIR) / "panda_spheres.sdf").exists()


@pytest.mark.parametrize("command", [["mpc", "unicycle"], ["demo", "torus"]])
def test_a_negative_seed_is_named(capsys, command):
    assert main(command + ["--seed", "-1"]) == 2
    assert "--seed must be >= 0, got -1" in capsys.readouterr().err


def test_more_jobs_than_cores_run_as_many_as_cores(tmp_path, capsys):
    out = tmp_path / "j"
    assert main(["bench", "spacecraft", "--trials", "1", "--methods", "escp", "--jobs", "1000", "--out", str(out)]) == 0
    assert f"--jobs 1000 is more than the {os.cpu_count()} cores here" in capsys.readouterr().out
    assert len((out / "results.jsonl").read_text().splitlines()) == 1


def _record(method: str, trial: int) -> dict:
    return {"method": method, "trial": trial, "status": "converged", "success": True, "solve_time_s": 0.5}


def test_a_live_run_locks_its_out_and_a_second_run_is_refused_naming_its_pid(tmp_path, capsys):
    from escp_drake.benchmark.run_folder import prepare_output

    out = tmp_path / "o"
    settings = {"robot": "spacecraft"}
    _, _, lock = prepare_output(out, settings)
    try:
        for flags in ([], ["--resume"], ["--overwrite"]):
            args = ["bench", "spacecraft", "--trials", "1", "--methods", "escp", "--out", str(out)]
            assert main(args + flags) == 2
            err = capsys.readouterr().err
            assert f"pid {os.getpid()}" in err and "another run" in err
    finally:
        lock.release()
    assert prepare_output(out, settings, resume=True)[2].release() is None  # free again once released


@pytest.mark.parametrize(
    "junk",
    [
        "42",
        "null",
        "[1,2]",
        '{"foo":1}',
        '{"method": "escp", "trial": "1"}',
        '{"meth',
        # hand-edited records: a field the summary reads missing, or of the wrong type
        '{"method": "escp", "trial": 1}',
        '{"method": "escp", "trial": 1, "success": true, "solve_time_s": 1.0, "cost": "abc"}',
        '{"method": "escp", "trial": 1, "success": "no", "solve_time_s": 1.0}',
    ],
)
def test_resume_skips_torn_and_foreign_lines_with_a_warning_and_drops_duplicates(tmp_path, capsys, junk):
    from escp_drake.benchmark.run_folder import prepare_output

    out = tmp_path / "o"
    out.mkdir()
    settings = {"robot": "spacecraft"}
    (out / "settings.json").write_text(json.dumps(settings))
    lines = [json.dumps(_record("escp", 0)), junk, json.dumps(_record("escp", 1)), json.dumps(_record("escp", 0))]
    (out / "results.jsonl").write_text("\n".join(lines))  # no newline at the end: the last line may be torn
    stream, done, lock = prepare_output(out, settings, resume=True)
    lock.release()
    err = capsys.readouterr().err
    assert [(r["method"], r["trial"]) for r in done] == [("escp", 0), ("escp", 1)]
    assert "line 2" in err and "line 4 repeats trial 0" in err
    # the file holds each kept record once, on lines of their own, ready for the next to be appended
    text = stream.read_text()
    assert text.endswith("\n") and [json.loads(s) for s in text.splitlines()] == done


def test_a_torn_last_line_does_not_swallow_the_next_record(tmp_path):
    from escp_drake.benchmark.run_folder import prepare_output

    out = tmp_path / "o"
    out.mkdir()
    settings = {"robot": "spacecraft"}
    (out / "settings.json").write_text(json.dumps(settings))
    (out / "results.jsonl").write_text(json.dumps(_record("escp", 0)))  # complete but unterminated
    stream, done, lock = prepare_output(out, settings, resume=True)
    lock.release()
    with open(stream, "a") as f:
        f.write(json.dumps(_record("escp", 1)) + "\n")
    assert [json.loads(s)["trial"] for s in stream.read_text().splitlines()] == [0, 1]


def test_trials_are_submitted_a_few_ahead_of_the_workers_not_all_up_front(monkeypatch):
    import escp_drake.benchmark.harness as harness

    outstanding, most = [0], [0]

    def fake_trial(robot, method, trial, *rest):
        time.sleep(0.01)
        outstanding[0] -= 1
        return _record(method, trial)

    real_submit = harness.ThreadPoolExecutor.submit

    def counting_submit(self, fn, *args):
        outstanding[0] += 1
        most[0] = max(most[0], outstanding[0])
        return real_submit(self, fn, *args)

    monkeypatch.setattr(harness, "run_trial", fake_trial)
    monkeypatch.setattr(harness.ThreadPoolExecutor, "submit", counting_submit)
    records = harness.run_benchmark("spacecraft", 200, 0, ["escp"], jobs=2, progress=False)
    assert sorted(r["trial"] for r in records) == list(range(200))
    assert most[0] <= 4  # 2 * jobs in flight at most


@pytest.mark.slow
def test_sigterm_stops_the_run_like_sigint_keeps_the_finished_trials_and_exits_143(tmp_path):
    out = tmp_path / "run"
    cmd = CLI + ["bench", "spacecraft", "--trials", "12", "--methods", "escp", "--jobs", "2", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for(lambda: _lines(out / "results.jsonl") >= 1)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143, stderr
    assert "interrupted" in stderr and (out / "summary.md").exists()
    kept = _lines(out / "results.jsonl")
    assert 1 <= kept < 12 and len(json.loads((out / "results.json").read_text())) == kept
    left = subprocess.run(["pgrep", "-f", f"--out {out}"], capture_output=True, text=True).stdout.split()
    assert left == []  # no trial process left computing


def test_a_failed_write_stops_the_run_at_once_naming_the_path(tmp_path):
    import resource

    out = tmp_path / "full"
    cmd = CLI + ["bench", "spacecraft", "--trials", "6", "--methods", "escp", "--out", str(out)]

    def small_files():  # ulimit -f: any file past 200 bytes fails to grow (a full disk's ENOSPC the same way)
        resource.setrlimit(resource.RLIMIT_FSIZE, (200, 200))

    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, preexec_fn=small_files)
    assert done.returncode == 2, done.stderr
    assert "results.jsonl" in done.stderr and "the run stopped, 1 trials had finished" in done.stderr
    assert "Traceback" not in done.stderr


@pytest.mark.skipif(not Path("/sys").is_dir(), reason="needs a read-only /sys (Linux)")
@pytest.mark.parametrize("command", [["mpc", "spacecraft"], ["demo", "manipulator"]])
def test_html_on_a_read_only_file_system_is_refused_before_the_run_even_for_root(monkeypatch, capsys, command):
    import escp_drake.control.spacecraft_loop as loop
    import escp_drake.examples as examples

    def must_not_run(*args, **kwargs):
        raise AssertionError("the run started")

    monkeypatch.setattr(loop, "spacecraft_closed_loop", must_not_run)
    monkeypatch.setattr(examples, "torus_arm", must_not_run)
    assert main(command + ["--html", "/sys/escp_probe.html"]) == 2
    err = capsys.readouterr().err
    assert "--html" in err and "not writable" in err
    assert not Path("/sys/escp_probe.html").exists()


@pytest.mark.parametrize("limit", [0, 0.0, -1.0, float("nan"), float("inf"), True, "1"])
def test_replan_refuses_a_time_limit_that_solve_would_refuse(limit):
    from escp_drake.examples import point_mass

    solver = EscpSolver(point_mass(0, num_knots=10))
    with pytest.raises(ValueError, match="time_limit"):
        solver.replan(solver.problem.x0, None, time_limit=limit)
    with pytest.raises(ValueError, match="time_limit"):
        EscpParameters(time_limit=limit)


class _BadPenalty:
    """A penalty whose evaluate returns the wrong shapes, in one of three ways."""

    name = "bad"
    num_rows = 2

    def __init__(self, how: str):
        self.how = how

    def evaluate(self, X):
        K, N = X.shape
        g, J = np.full((K, 2), -1.0), np.zeros((K, 2, N))
        if self.how == "rows":
            return np.full((K, 3), -1.0), np.zeros((K, 3, N))
        if self.how == "jacobian":
            return g, np.zeros((K, N))
        return g[:-1], J[:-1]  # K - 1 knots


@pytest.mark.parametrize("how", ["rows", "jacobian", "knots"])
def test_a_penalty_of_the_wrong_shape_is_named_at_its_first_evaluation(how):
    import dataclasses

    from escp_drake.examples import point_mass

    problem = dataclasses.replace(point_mass(0, num_knots=10), penalties=[_BadPenalty(how)])
    with pytest.raises(ValueError, match=r"problem.penalties\[0\] \(_BadPenalty, num_rows = 2\) returned values"):
        solve(problem)


@pytest.mark.parametrize("push", ["20.5", "1e6", "1e300", "inf", "nan", "-1"])
def test_a_disturbance_beyond_the_flyers_bounds_is_refused_naming_the_bound(monkeypatch, capsys, push):
    import escp_drake.control.spacecraft_loop as loop

    def must_not_run(*args, **kwargs):
        raise AssertionError("the run started")

    monkeypatch.setattr(loop, "spacecraft_closed_loop", must_not_run)
    assert main(["mpc", "spacecraft", "--disturbance", push]) == 2
    assert "--disturbance must be in [0, 20]" in capsys.readouterr().err


LIMITED = """<?xml version="1.0"?>
<robot name="limited">
  <link name="world"/>
  <link name="arm">
    <inertial>
      <mass value="1"/><origin xyz="0 0 -0.5"/>
      <inertia ixx="0.1" iyy="0.1" izz="0.01" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <joint name="elbow" type="revolute">
    <parent link="world"/><child link="arm"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="5" velocity="3"/>
  </joint>
</robot>
"""


@pytest.mark.parametrize(
    "args, says",
    [
        (["--goal-q", "-1", "--bounds", "-1"], "--bounds must be finite and > 0"),
        (["--goal-q", "-1,", "--margin", "nan"], "--margin must be finite and >= 0"),
        (["--goal-q", "2.5"], "--goal-q[0] = 2.5 is outside the limits [-2, 2] of joint 'elbow'"),
        (["--start-q", "-2.5", "--goal-q", "1"], "--start-q[0] = -2.5 is outside the limits [-2, 2] of joint 'elbow'"),
        (["--goal-q", "nan"], "--goal-q[0] = nan is not finite"),
    ],
)
def test_plan_checks_its_flags_first_and_names_them(tmp_path, capsys, args, says):
    (tmp_path / "limited.urdf").write_text(LIMITED)
    assert main(["plan", str(tmp_path / "limited.urdf")] + args) == 2
    err = capsys.readouterr().err
    assert says in err and "start_q" not in err and "goal_q" not in err


def test_plan_takes_a_negative_list_after_its_flag(tmp_path, capsys):
    """``--goal-q -1,0`` (not only ``--goal-q=-1,0``) reaches the goal check: here its length."""
    (tmp_path / "limited.urdf").write_text(LIMITED)
    assert main(["plan", str(tmp_path / "limited.urdf"), "--goal-q", "-1,0"]) == 2
    assert "--goal-q has 2 values; the plant has 1 positions" in capsys.readouterr().err


def test_solves_in_two_threads_on_one_cached_model_get_the_answers_they_get_alone():
    """Problems on the per-process cached models share a plant context: solves in two threads
    wait for each other (model/drake_lock.py) instead of reading each other's positions."""
    import threading

    from escp_drake.robots.drake_models import example_problem
    from escp_drake.scp.parameters import GustoParameters

    params = EscpParameters(gusto=GustoParameters(max_iterations=8), coarse_start=None, finishes=())
    problems = [example_problem("pendulum", seed)[0] for seed in (5, 6)]
    alone = [solve(p, params) for p in problems]
    together: list = [None, None]
    errors: list = []

    def run(i):
        try:
            together[i] = solve(problems[i], params)
        except Exception as exc:  # noqa: BLE001 (any error in a thread is the failure asserted below)
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(i,)) for i in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    for a, b in zip(alone, together):
        assert a.iterations == b.iterations
        np.testing.assert_allclose(b.states, a.states, atol=1e-9)


def test_a_budget_the_coarse_start_spends_ends_the_solve_without_the_fine_linearisation():
    """A time limit no coarse start can keep: the solve stops where the coarse start did (its
    iterate, 0 fine iterations), with the figures of that iterate, and says so."""
    from escp_drake.robots.drake_models import example_problem

    problem, _ = example_problem("pendulum", 3)
    result = solve(problem, EscpParameters(time_limit=1e-3))
    assert result.status is ed.Status.TIME_LIMIT and result.iterations == 0
    assert result.coarse is not None and "used by the coarse start" in result.message
    X, U = problem.default_guess()
    np.testing.assert_array_equal(result.states, X)  # the coarse start did not converge: the guess
    assert result.dynamics_error == pytest.approx(float(np.max(np.abs(problem_residual(problem, X, U)))))


def test_a_budget_spent_by_the_coarse_start_reports_the_whole_penalty_integral():
    """Stopped at the first iterate, the result's penalty is the integral of G_b there with the
    rows between the knots in it, as every other result's is: here a straight line through the
    ISS module, whose rows between the knots are violated as well as the knots'."""
    import dataclasses

    from escp_drake.robots.spacecraft import spacecraft_problem
    from escp_drake.transcription.discrete_problem import DiscreteProblem

    problem = dataclasses.replace(spacecraft_problem(seed=0)[0], initial_guess=None)
    result = solve(problem, EscpParameters(time_limit=1e-3))
    assert result.status is ed.Status.TIME_LIMIT and result.iterations == 0
    d = DiscreteProblem(problem)
    knots_only = d.penalty_total(d.penalty_values(result.states))
    assert result.penalty == pytest.approx(d.penalty_integral(result.states), rel=1e-12)
    assert result.penalty > knots_only > 0.0


def problem_residual(problem, X, U):
    from escp_drake.transcription.discretization import residual

    return residual(problem.system, problem.discretization, X, U, problem.steps, problem.substeps)


FLOATING_ARM = """<?xml version="1.0"?>
<robot name="floating">
  <link name="base_link">
    <inertial><mass value="1"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="arm">
    <inertial><mass value="1"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="base_link"/><child link="arm"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="5" velocity="1"/>
  </joint>
</robot>
"""


def test_plan_on_a_floating_base_suggests_the_body_to_weld(tmp_path, capsys):
    (tmp_path / "floating.urdf").write_text(FLOATING_ARM)
    assert main(["plan", str(tmp_path / "floating.urdf"), "--goal-q", "1.0"]) == 2
    err = capsys.readouterr().err
    assert "the plant has 8 positions, 7 of them the free base 'base_link'" in err
    assert "--weld-base base_link" in err
    assert main(["plan", str(tmp_path / "floating.urdf"), "--goal-q", "1.0", "--weld-base", "base_link"]) == 0


TWO_LINKS = """<?xml version="1.0"?>
<robot name="two">
  <link name="world"/>
  <link name="l1"><inertial><mass value="1"/>INERTIA</inertial></link>
  <link name="l2"><inertial><mass value="1"/>INERTIA</inertial></link>
  <link name="tip"/>
  <joint name="j1" type="revolute"><parent link="world"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="5" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.5 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="5" velocity="1"/></joint>
  <joint name="t" type="fixed"><parent link="l2"/><child link="tip"/><origin xyz="0.5 0 0"/></joint>
</robot>
""".replace("INERTIA", '<inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/>')


def test_plan_to_a_task_space_target_reaches_it_and_an_unreachable_one_is_refused_first(tmp_path, capsys):
    (tmp_path / "two.urdf").write_text(TWO_LINKS)
    model = str(tmp_path / "two.urdf")
    base = ["plan", model, "--start-q", "0.3,0.5", "--goal-frame", "tip"]
    assert main(base + ["--goal-position", "3,0,0"]) == 2
    err = capsys.readouterr().err
    assert "is 3.000 m from joint 'j1', beyond the reach of the chain to 'tip' (1.000 m)" in err
    assert main(base + ["--goal-position", "-0.4,0.6,0"]) == 0  # 0.72 m away: within reach
    out = capsys.readouterr().out
    assert "converged" in out and "validation        passed" in out
    assert main(["plan", model, "--goal-frame", "tip"]) == 2
    assert "--goal-frame and --goal-position go together" in capsys.readouterr().err


def test_a_result_gives_drake_trajectories_of_its_states_and_held_controls():
    from escp_drake.examples import point_mass

    result = solve(point_mass(0, num_knots=12))
    x, u = result.state_trajectory(), result.input_trajectory()
    t = result.times
    for k in range(len(t) - 1):
        np.testing.assert_allclose(x.value(t[k])[:, 0], result.states[k], atol=1e-12)
        mid = 0.5 * (t[k] + t[k + 1])
        np.testing.assert_allclose(x.value(mid)[:, 0], 0.5 * (result.states[k] + result.states[k + 1]), atol=1e-12)
        np.testing.assert_allclose(u.value(mid)[:, 0], result.controls[k], atol=1e-12)
        np.testing.assert_allclose(u.value(t[k])[:, 0], result.controls[k], atol=1e-12)  # held from t_k on
    np.testing.assert_allclose(x.value(t[-1])[:, 0], result.states[-1], atol=1e-12)
    assert x.start_time() == t[0] and u.end_time() == t[-1]


@pytest.mark.parametrize(
    "out, says",
    [("", "give a folder for the results"), ("FILE", "is a file, not a folder"), ("FILE/sub", "cannot be made")],
)
def test_bench_out_names_what_is_wrong_with_it(tmp_path, capsys, out, says):
    (tmp_path / "FILE").write_text("x")
    target = out if out == "" else str(tmp_path / out)
    assert main(["bench", "spacecraft", "--trials", "1", "--methods", "escp", "--out", target]) == 2
    assert says in capsys.readouterr().err


def test_resume_of_a_run_whose_results_were_deleted_is_refused(tmp_path):
    from escp_drake.benchmark.run_folder import prepare_output

    out = tmp_path / "o"
    settings = {"robot": "spacecraft"}
    prepare_output(out, settings)[2].release()
    (out / "results.jsonl").unlink()
    with pytest.raises(ValueError, match="no results.jsonl"):
        prepare_output(out, settings, resume=True)
