"""Simulation in the loop (Drake Simulator), Meshcat's offline page in a real browser, and the plots."""

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from escp_drake import Status, solve
from escp_drake.examples import attitude_slew, torus_arm
from escp_drake.robots.arm import arm_problem
from escp_drake.robots.spacecraft import spacecraft_problem
from escp_drake.sim.validation import validate

CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--window-size=800,600",
    "--virtual-time-budget=8000",
]


@pytest.fixture(scope="module")
def arm_solution():
    problem, arm = arm_problem(seed=1)
    result = solve(problem)
    assert result.status is Status.CONVERGED
    return problem, arm, result


@pytest.fixture(scope="module")
def spacecraft_solution():
    problem, flyer = spacecraft_problem(seed=1)
    result = solve(problem)
    assert result.status is Status.CONVERGED
    return problem, flyer, result


def test_arm_validates_in_the_simulator(arm_solution):
    problem, arm, result = arm_solution
    report = validate(problem, result, arm)
    assert report.passed, report.summary()
    assert report.sim_manifold_error <= 1e-8
    assert report.knot_deviation <= report.knot_tolerance
    assert 0 < report.knot_deviation  # the simulation is a different computation: it does differ
    assert report.min_signed_distance is not None and report.min_signed_distance >= 0.0
    assert len(report.trajectory.times) == 4 * (problem.num_knots - 1) + 1


def test_spacecraft_validates_in_the_simulator(spacecraft_solution):
    problem, flyer, result = spacecraft_solution
    report = validate(problem, result, flyer)
    assert report.passed, report.summary()
    assert report.sim_manifold_error <= 1e-8
    assert report.knot_deviation <= report.knot_tolerance
    assert report.min_signed_distance >= 0.0


def test_a_trajectory_validates_as_the_result_it_came_from(spacecraft_solution):
    """validate takes any trajectory: the result's own, and one without a claimed cost (the
    problem's discrete cost at it is taken), give the result's figures; a malformed one is refused."""
    from escp_drake import Trajectory

    problem, flyer, result = spacecraft_solution
    direct = validate(problem, result, flyer)
    traj = result.trajectory()
    assert isinstance(traj, Trajectory) and traj.cost == result.cost
    via = validate(problem, traj, flyer)
    unclaimed = validate(problem, Trajectory(result.times, result.states, result.controls), flyer)
    assert via.knot_deviation == direct.knot_deviation and via.sim_cost == direct.sim_cost
    assert abs(unclaimed.cost - result.cost) <= 1e-12 * max(1.0, abs(result.cost)) and unclaimed.passed
    with pytest.raises(ValueError, match=r"trajectory: 2 times need 2 states and 1 controls"):
        Trajectory(result.times[:2], result.states, result.controls)
    knot_values = np.vstack([result.controls, result.controls[-1:]])  # a first-order hold's K controls
    with pytest.raises(ValueError, match=r"trajectory\.cost: a first-order hold's trajectory .* must claim its cost"):
        validate(problem, Trajectory(result.times, result.states, knot_values), flyer)


def test_knot_deviation_shrinks_as_h_squared():
    """The tolerance is tied to the scheme's order: halving h quarters the gap to the flow."""
    devs = []
    for K in (31, 61):
        problem = torus_arm(seed=0, num_knots=K)
        result = solve(problem)
        devs.append(validate(problem, result).knot_deviation)
    assert 3.0 < devs[0] / devs[1] < 5.0


def test_a_wrong_solution_fails_and_says_why():
    problem = attitude_slew(seed=2)
    result = solve(problem)
    result.controls = result.controls * 1.05  # no longer the controls of these states
    report = validate(problem, result)
    assert not report.passed
    assert any("knot deviation" in f for f in report.failures)
    assert any("goal error" in f for f in report.failures)


def _png_pixels(path: Path) -> np.ndarray:
    """RGB pixels of a PNG file (Pillow comes with matplotlib)."""
    from PIL import Image

    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB")).astype(np.int32)


@pytest.fixture(scope="module")
def chromium():
    exe = shutil.which("chromium")
    if exe is None:
        # Debian's package, installed where missing so that this test runs in CI too
        subprocess.run(["apt-get", "update", "-qq"], check=True, capture_output=True)
        subprocess.run(["apt-get", "install", "-y", "-qq", "chromium"], check=True, capture_output=True)
        exe = shutil.which("chromium")
    assert exe, "chromium could not be installed"
    return exe


@pytest.mark.slow
def test_offline_page_shows_the_scene_in_a_real_browser(arm_solution, chromium, tmp_path):
    from escp_drake.sim.visualization import animate_in_meshcat, write_static_html

    problem, arm, result = arm_solution
    meshcat, report = animate_in_meshcat(problem, result, arm)
    assert report.passed
    page = write_static_html(meshcat, tmp_path / "arm.html")
    assert page.stat().st_size > 100_000
    shot = tmp_path / "arm.png"
    subprocess.run(
        [chromium, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}", f"--screenshot={shot}", page.as_uri()],
        check=True,
        capture_output=True,
        timeout=180,
    )
    img = _png_pixels(shot)
    assert img.shape[:2] == (600, 800)
    # Meshcat's empty background is a smooth grey gradient; the robot and the scene add edges and
    # many distinct colours across a large part of the picture
    canvas = img[30:, :, :]
    colours = len({tuple(c) for c in canvas.reshape(-1, 3)[::7]})
    assert colours > 500
    grad = np.abs(np.diff(canvas.astype(float), axis=1)).sum(axis=2)
    assert (grad > 30).mean() > 0.01  # edges over more than 1 % of the picture
    # the white arm spheres: bright, low-saturation pixels over a visible area
    bright = (canvas.min(axis=2) > 200) & (canvas.max(axis=2) - canvas.min(axis=2) < 20)
    assert bright.mean() > 0.005


def test_plots_are_written(arm_solution, tmp_path):
    from escp_drake.sim.visualization import write_plots

    _, _, result = arm_solution
    paths = write_plots(result, tmp_path, name="arm")
    assert [p.name for p in paths] == ["convergence.png", "trajectory.png"]
    for p in paths:
        img = _png_pixels(p)
        assert img.shape[0] > 300 and img.shape[1] > 500
        assert len({tuple(c) for c in img.reshape(-1, 3)[::11]}) > 20  # lines in several colours
        assert (img.min(axis=2) < 128).mean() > 0.005  # ink on the page


def test_plots_name_and_group_the_coordinates(arm_solution, tmp_path):
    from escp_drake.robots.spacecraft import free_flyer
    from escp_drake.sim.visualization import write_plots

    problem, _, result = arm_solution
    states, controls, groups = problem.system.labels()
    assert states[:2] == ["cos panda_joint1", "sin panda_joint1"] and controls[0] == "v panda_joint1"
    assert groups == {"joint positions": list(range(14))}
    flyer_states, flyer_controls, flyer_groups = free_flyer().labels()
    assert list(flyer_groups) == ["position", "velocity", "attitude", "rates"] and flyer_controls[3] == "Mx"
    grouped = _png_pixels(write_plots(result, tmp_path / "g", name="arm", system=problem.system)[1])
    plain = _png_pixels(write_plots(result, tmp_path / "p", name="arm")[1])
    assert grouped.shape == plain.shape  # one group: the same panels, now with names and the bounds drawn
    assert np.abs(grouped.astype(float) - plain.astype(float)).mean() > 0.1


def test_controls_outside_the_control_set_fail_the_validation_by_name():
    """The torus arm's joint rates are boxed in [-1, 1]: a plan asking 1 % more of one joint at one
    interval fails, whatever its replay, and the report says by how much."""
    problem = torus_arm(seed=0, num_knots=31)
    result = solve(problem)
    assert validate(problem, result).passed
    upper = problem.system.control_set.upper
    result.controls = result.controls.copy()
    result.controls[10, 2] = 1.01 * upper[2]
    report = validate(problem, result)
    assert abs(report.control_violation - 0.01 * upper[2]) < 1e-12
    assert any("outside the control set by 1.00e-02" in f for f in report.failures)


def test_the_knot_tolerance_is_at_most_the_tasks_goal_tolerance():
    """An estimate of the discretisation's error that runs to metres cannot pass a replay that leaves
    its plan by more than the task's own goal tolerance; within it, it passes."""
    import dataclasses

    from escp_drake.sim.validation import check

    problem = torus_arm(seed=0, num_knots=31)
    result = solve(problem)
    traj = validate(problem, result).trajectory
    task = dataclasses.replace(problem, goal_tolerance=0.05)
    off = dataclasses.replace(result, states=result.states.copy())
    off.states[15] += (
        0.03  # the plan's knot 15 where its replay is not (and off the manifold: the check reads only deviations)
    )
    assert check(task, off, traj, tol=10.0).passed
    off.states[15] += 0.05
    report = check(task, off, traj, tol=10.0)
    assert report.knot_tolerance == 0.05 and report.knot_deviation > 0.08
    assert any(f.startswith("knot deviation 8.") for f in report.failures)
    assert check(problem, off, traj, tol=10.0).passed  # no task tolerance: the estimate alone
