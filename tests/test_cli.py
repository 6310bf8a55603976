"""The command line: demos print their summary and exit 0 on convergence; bad names exit 2."""

import pytest

from escp_drake.cli import main


def test_demo_prints_the_summary(capsys):
    assert main(["demo", "double-integrator"]) == 0
    out = capsys.readouterr().out
    for field in (
        "status            converged",
        "iterations",
        "cost",
        "dynamics error",
        "manifold error",
        "solve time",
    ):
        assert field in out


def test_manipulator_demo_reports_the_minimum_signed_distance(capsys):
    assert main(["demo", "manipulator"]) == 0
    out = capsys.readouterr().out
    line = next(l for l in out.splitlines() if l.startswith("min signed dist"))
    assert float(line.split()[3]) >= 0.0


def test_unknown_names_exit_2(capsys):
    assert main(["demo", "submarine"]) == 2
    assert main(["demo", "manipulator", "--scene", "nowhere"]) == 2
    assert "not a known scene name" in capsys.readouterr().err


@pytest.mark.slow
def test_plan_takes_any_model_file_and_the_plant_validates_it(capsys, tmp_path):
    from escp_drake.robots.plant_system import drake_model

    pendulum = drake_model("drake/examples/pendulum/Pendulum.urdf")
    args = ["plan", pendulum, "--mode", "torque", "--goal-q", "1.2", "--horizon", "3", "--knots", "40"]
    assert main(args + ["--bounds", "5", "--html", str(tmp_path / "p.html")]) == 0
    out = capsys.readouterr().out
    assert "status            converged" in out and "on the plant itself" in out and "validation        passed" in out
    assert (tmp_path / "p.html").stat().st_size > 10_000
    # bad input names the option before any work
    assert main(args[:-4] + ["--goal-q", "1.2,0.3", "--bounds", "5"]) == 2
    assert "--goal-q has 2 values; the plant has 1 positions" in capsys.readouterr().err
    assert main(["plan", pendulum, "--mode", "torque", "--goal-q", "1.2"]) == 2
    assert "--bounds[0] (tau)" in capsys.readouterr().err  # the file's effort limit is infinite
    assert main(["plan", str(tmp_path / "none.urdf"), "--goal-q", "0"]) == 2
    assert "is not a file" in capsys.readouterr().err
    assert main(["plan", pendulum, "--goal-q", "0", "--package-path", "x"]) == 2
    assert "--package-path must be NAME=DIR" in capsys.readouterr().err


def test_mpc_bad_input_exits_2(capsys):
    assert main(["mpc", "unicycle", "--html", "x.html"]) == 2
    assert "no display yet" in capsys.readouterr().err
    assert main(["mpc", "spacecraft", "--disturbance", "-1"]) == 2
    assert "--disturbance must be in [0, 20]" in capsys.readouterr().err


def test_mpc_unicycle_prints_its_figures(capsys):
    assert main(["mpc", "unicycle", "--seed", "0"]) == 0
    out = capsys.readouterr().out
    assert "goal reached      yes" in out and "replans           32" in out


def test_plan_failing_inside_the_solve_is_a_message(capsys):
    from escp_drake.robots.plant_system import drake_model

    acrobot = drake_model("drake/examples/acrobot/Acrobot.urdf")
    # 3 knots over 60 s: the Gauss step cannot be solved at the guess, which is the user's input
    args = ["plan", acrobot, "--mode", "torque", "--goal-q", "3.14,0", "--horizon", "60", "--knots", "3"]
    assert main(args + ["--bounds", "20", "--discretization", "gauss2"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: problem.initial_guess") and "more knots" in err


def test_torque_plant_problems_state_a_goal_tolerance():
    from escp_drake.robots.drake_models import example_model
    from escp_drake.robots.plant_problem import TORQUE_GOAL_TOLERANCE, plant_problem

    model = example_model("pendulum")
    torque = plant_problem(model, "torque", [0.0], [1.0], 3.0, 20, bounds=5.0)
    assert torque.goal_tolerance == TORQUE_GOAL_TOLERANCE == 0.05
    assert plant_problem(model, "torque", [0.0], [1.0], 3.0, 20, bounds=5.0, goal_tolerance=0.2).goal_tolerance == 0.2
    assert plant_problem(model, "kinematic", [0.0], [1.0], 3.0, 20, bounds=5.0).goal_tolerance is None
    with pytest.raises(ValueError, match="goal_tolerance"):
        plant_problem(model, "torque", [0.0], [1.0], 3.0, 20, bounds=5.0, goal_tolerance=-1.0)


def test_bench_ray_address_errors_come_before_any_output(tmp_path, capsys):
    """A wrong --ray address is refused with the address and the reason, and leaves no output
    folder behind; neither needs Ray installed, nor waits on Ray's own retries."""
    out = tmp_path / "out"
    for address, words in (("127.0.0.1:1", "no Ray head answers there"), ("nohost", "give HOST:PORT")):
        assert main(["bench", "spacecraft", "--trials", "1", "--ray", address, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert f"--ray {address!r}" in err and words in err
        assert not out.exists()
    assert main(["bench", "spacecraft", "--trials", "1", "--ray", " ", "--out", str(out)]) == 2
    assert "--ray needs an address" in capsys.readouterr().err


def test_plan_with_an_absurd_gravity_is_an_error_not_drakes_assertion(capsys):
    """A gravity that overflows the stage points: the stage error, by name (never Drake's
    SetPositions assertion, which reached the user as a SystemExit)."""
    from escp_drake.robots.plant_system import drake_model

    model = drake_model("drake/examples/acrobot/Acrobot.urdf")
    args = ["plan", model, "--mode", "torque", "--gravity", "1e300,0,0", "--goal-q", "1,1", "--bounds", "5"]
    assert main(args) == 2
    assert "stage points are not finite" in capsys.readouterr().err
