"""The command line: demos print their summary and exit 0 on convergence; bad names exit 2."""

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
