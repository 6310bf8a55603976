"""The benchmark harness: well-formed outputs, failures recorded, the same seed giving the same instances."""

import json

import numpy as np
import pytest


from escp_drake.benchmark import METHODS, run_benchmark, summarize
from escp_drake.benchmark.harness import RECORD_FIELDS, make_instance, write_outputs


@pytest.mark.slow
def test_small_run_writes_well_formed_outputs(tmp_path):
    methods = ["escp", "scp-chart"]
    records = run_benchmark("manipulator", trials=2, seed=3, methods=methods, jobs=2, progress=False, max_iterations=40)
    assert len(records) == 4
    for r in records:
        assert set(RECORD_FIELDS) <= set(r)
        assert isinstance(r["success"], bool)
    summary = summarize(records, methods)
    paths = write_outputs(records, summary, tmp_path, "manipulator", "test")
    assert [p.name for p in paths] == ["results.json", "summary.json", "summary.md", "summary.png"]
    loaded = json.loads(paths[0].read_text())
    assert [(r["method"], r["trial"]) for r in loaded] == [("escp", 0), ("scp-chart", 0), ("escp", 1), ("scp-chart", 1)]
    assert json.loads(paths[1].read_text())["methods"]["escp"]["trials"] == 2
    assert "| escp |" in paths[2].read_text()
    assert paths[3].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and paths[3].stat().st_size > 10_000


def test_results_do_not_depend_on_jobs():
    a = run_benchmark("spacecraft", trials=2, seed=1, methods=["escp"], jobs=1, progress=False)
    b = run_benchmark("spacecraft", trials=2, seed=1, methods=["escp"], jobs=2, progress=False)
    for ra, rb in zip(a, b):
        assert ra["seed"] == rb["seed"] and ra["status"] == rb["status"] and ra["iterations"] == rb["iterations"]
        assert ra["cost"] == pytest.approx(rb["cost"], rel=1e-9)


@pytest.mark.slow
def test_same_seed_same_instances():
    i1, i2 = make_instance("manipulator", 1005), make_instance("manipulator", 1005)
    assert np.array_equal(i1.problem.x0, i2.problem.x0)
    assert np.array_equal(i1.problem.instance.goal, i2.problem.instance.goal)
    assert not np.array_equal(i1.problem.x0, make_instance("manipulator", 1006).problem.x0)


def test_a_method_that_raises_is_a_recorded_failure(monkeypatch):
    def broken(instance, params):
        raise RuntimeError("this method is broken")

    monkeypatch.setitem(METHODS, "broken", broken)
    records = run_benchmark("spacecraft", trials=1, seed=0, methods=["broken", "escp"], progress=False)
    bad, good = records
    assert bad["status"] == "error" and bad["success"] is False and "this method is broken" in bad["message"]
    assert good["method"] == "escp" and good["status"] is not None


@pytest.mark.slow
def test_a_method_that_hangs_is_killed_and_recorded(monkeypatch):
    import time as _time

    def hangs(instance, params):
        while True:
            _time.sleep(1.0)

    monkeypatch.setitem(METHODS, "hangs", hangs)
    t = _time.perf_counter()
    (rec,) = run_benchmark("spacecraft", trials=1, seed=0, methods=["hangs"], progress=False, time_limit=1.0, grace=3.0)
    assert rec["status"] == "timeout" and rec["success"] is False
    assert _time.perf_counter() - t < 20.0


def _easy_instance(discretization):
    """A collision-free straight line, 40 knots, and a guess with zero controls (so that every
    method must iterate: the straight line with its own speeds would already be the optimum)."""
    from escp_drake import Problem
    from escp_drake.benchmark.harness import Instance
    from escp_drake.robots.arm import arm_problem, build_arm

    arm = build_arm("table_shelves")
    p, _ = arm_problem(seed=5, arm=arm, require_collision=False, num_knots=40, discretization=discretization)
    assert p.penalties[0].min_distance(p.initial_guess[0]) > 0
    X, U = p.initial_guess
    easy = Problem(
        p.system,
        p.horizon,
        p.num_knots,
        p.x0,
        p.constraints,
        penalties=p.penalties,
        initial_guess=(X, np.zeros_like(U)),
        discretization=p.discretization,
        instance=p.instance,
    )
    return Instance("manipulator", 5, easy, arm)


@pytest.fixture(scope="module")
def easy_instance():
    return _easy_instance("gauss2")  # the arm's default scheme


# DirectCollocation and Crocoddyl are for torque-driven plants: their easy instances are in
# test_dircol.py and test_crocoddyl.py
TORQUE_ONLY = ("drake-dircol", "crocoddyl")


@pytest.mark.slow
@pytest.mark.parametrize("method", sorted(m for m in METHODS if not m.startswith(TORQUE_ONLY)))
def test_each_method_solves_an_easy_instance(method, easy_instance):
    from escp_drake import EscpParameters
    from escp_drake.robots.arm import NUM_JOINTS

    if method == "drake-nlp-ipopt":
        # IPOPT (quasi-Newton Hessian) stopped at a tiny step after 120 s on the Gauss form of this
        # instance, with the dynamics met to 1e-16 (measured); it solves the midpoint form in 35 s
        easy_instance = _easy_instance("midpoint")
    out = METHODS[method](easy_instance, EscpParameters(time_limit=120.0))
    assert out.converged, out.message
    p = easy_instance.problem
    # TrajOpt stops once its penalised dynamics are within its constraint tolerance (1e-4,
    # FACTS.md), so its states are off the circles by about what its dynamics leave
    assert p.system.manifold_error(out.states) < (1e-4 if method.startswith("trajopt") else 1e-6)
    # a shooting-finished trajectory solves the continuous PMP with a continuous control; its
    # residual in the midpoint rule with the interval means of that control is O(h^3) per step
    assert out.dynamics_error < (1e-4 if out.finished_by == "shooting" else 1e-6)
    q_end = np.arctan2(out.states[-1, 1::2], out.states[-1, 0::2])
    assert np.max(np.abs(q_end - easy_instance.problem.instance.goal)) < 1e-4
    assert out.controls.shape == (p.num_knots - 1, NUM_JOINTS)


def test_bad_arguments():
    with pytest.raises(ValueError, match=r"--methods: unknown \['nope'\]"):
        run_benchmark("manipulator", 1, 0, ["nope"], progress=False)
    with pytest.raises(ValueError, match=r"--trials must be >= 1"):
        run_benchmark("manipulator", 0, 0, ["escp"], progress=False)


def test_scp_chart_on_the_spacecraft_validates_against_the_quaternion_simulator():
    from escp_drake.benchmark.harness import run_trial

    chart = run_trial("spacecraft", "scp-chart", 0, 2, None, 60.0, 100)
    escp = run_trial("spacecraft", "escp", 0, 2, None, 60.0, 100)
    assert chart["success"] and escp["success"], (chart["message"], escp["message"])
    # the MRP chart's midpoint rule is another discretisation of the same problem: nearly the same optimum
    assert abs(chart["cost"] - escp["cost"]) < 1e-3 * escp["cost"]
    assert chart["sim_manifold_error"] < 1e-8


def test_summary_compares_escp_instance_by_instance():
    """Synthetic records: 'slow' takes 3x escp's time on every trial but the first, where it takes
    half; 'cheap' is cheaper than escp on trial 2 only and fails on trial 3."""

    def rec(method, trial, t, cost, success=True):
        return {
            "method": method,
            "trial": trial,
            "seed": trial,
            "status": "converged",
            "success": success,
            "iterations": 1,
            "cost": cost,
            "sim_cost": cost,
            "dynamics_error": 0.0,
            "manifold_error": 0.0,
            "sim_manifold_error": 0.0,
            "min_signed_distance": 0.1,
            "goal_error": 0.0,
            "solve_time_s": t,
        }

    records = []
    for t in range(5):
        e = 0.1 * (t + 1)
        records += [
            rec("escp", t, e, 1.0),
            rec("slow", t, 0.5 * e if t == 0 else 3.0 * e, 1.0),
            rec("cheap", t, e, 0.9 if t == 2 else 1.1, success=t != 3),
        ]
    # a trial that raised has no time and no cost: it is left out of the comparisons
    records.append(dict(rec("raised", 0, None, None, success=False), status="error"))
    records += [rec("raised", t, 0.2 * (t + 1), 1.0) for t in range(1, 5)]
    s = summarize(records, ["escp", "slow", "cheap", "raised"])
    assert s["escp_time_vs"]["raised"] == {"both_ran": 4, "median_time_ratio": 2.0, "escp_faster": 4}
    assert s["escp_cost_vs"]["raised"] == {"both_solved": 4, "escp_cost_not_higher": 4}
    assert s["escp_time_vs"]["slow"] == {"both_ran": 5, "median_time_ratio": 3.0, "escp_faster": 4}
    assert s["escp_time_vs"]["cheap"]["median_time_ratio"] == pytest.approx(1.0)
    assert s["escp_cost_vs"]["cheap"] == {"both_solved": 4, "escp_cost_not_higher": 3}
    assert s["escp_cost_lowest"] == {"escp_solved": 5, "lowest": 4}
    from escp_drake.benchmark.harness import summary_markdown

    md = summary_markdown(s, "spacecraft", "test")
    assert "- slow: escp's cost not higher on 5 of 5; time 3.000 x escp's (median), escp faster on 4 of 5" in md
    assert "lowest of all methods' (to 1e-6) on 4 of the 5 instances" in md


def test_the_summary_counts_false_successes():
    def rec(method, trial, status, success):
        return {
            "method": method,
            "trial": trial,
            "status": status,
            "success": success,
            "dynamics_error": 0.0,
            "manifold_error": 0.0,
            "sim_manifold_error": 0.0,
            "cost": 1.0,
            "solve_time_s": 0.1,
            "iterations": 1,
        }

    records = [
        rec("escp", 0, "converged", True),
        rec("escp", 1, "converged", False),
        rec("escp", 2, "unsafe", False),
        rec("trajopt", 0, "converged", False),
        rec("trajopt", 1, "converged", False),
        rec("trajopt", 2, "iteration_limit", False),
    ]
    summary = summarize(records, ["escp", "trajopt"])
    assert summary["methods"]["escp"]["false_successes"] == 1  # an honest "unsafe" is not one
    assert summary["methods"]["trajopt"]["false_successes"] == 2


@pytest.mark.slow
@pytest.mark.parametrize("method", ["drake-kto-snopt", "drake-kto-ipopt"])
def test_drakes_kinematic_trajectory_optimization_resampled_validates(method, easy_instance):
    """KTO's spline resampled at the knots with the held controls u_k = (q_{k+1} - q_k) / h is a
    trajectory of the embedded arm: the Simulator's replay of those controls passes."""
    from types import SimpleNamespace

    from escp_drake import EscpParameters
    from escp_drake.sim.validation import validate

    p = easy_instance.problem
    out = METHODS[method](easy_instance, EscpParameters(time_limit=120.0))
    assert out.converged, out.message
    cost = float(np.einsum("k,ki,ij,kj->", p.steps, out.controls, p.cost_R, out.controls))
    report = validate(
        p, SimpleNamespace(times=out.times, states=out.states, controls=out.controls, cost=cost), easy_instance.robot
    )
    assert report.passed, report.failures
    assert report.knot_deviation < 1e-8  # the held controls turn each joint by exactly its chord


def test_the_kto_resampling_and_escps_cost_on_a_straight_line():
    """q(t) = q0 + (qf - q0) t / T resampled: u_k = (qf - q0) / T at every interval, and escp's cost
    sum_k h |u_k|^2 = |qf - q0|^2 / T, by hand."""
    from pydrake.trajectories import PiecewisePolynomial

    from escp_drake.benchmark.drake_kto import resample
    from escp_drake.robots.arm import arm_problem, build_arm

    p, _ = arm_problem(seed=2, arm=build_arm("table_shelves"), num_knots=30)
    q0, qf = p.instance.start, p.instance.goal
    line = PiecewisePolynomial.FirstOrderHold([0.0, p.horizon], np.column_stack([q0, qf]))
    Q, X, U = resample(p, line)
    assert np.allclose(U, (qf - q0) / p.horizon) and np.allclose(Q[[0, -1]], [q0, qf])
    assert np.abs(p.system.manifold_error(X)) < 1e-15
    cost = float(np.einsum("k,ki,ij,kj->", p.steps, U, p.cost_R, U))
    assert cost == pytest.approx(float(np.sum((qf - q0) ** 2)) / p.horizon, rel=1e-12)


def test_kto_on_a_robot_that_is_not_an_arm_is_a_recorded_failure():
    (rec,) = run_benchmark("spacecraft", trials=1, seed=0, methods=["drake-kto-snopt"], progress=False)
    assert rec["status"] == "error" and rec["success"] is False and "is for the arm" in rec["message"]
