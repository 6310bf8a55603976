"""Collision filters from an SRDF and from sampling, on a chain whose base and second link are
always 1 cm apart (or always overlap): unfiltered, every configuration is refused; filtered, the
pair is never checked, by the planner and by the replay alike."""

import pytest

from escp_drake import solve
from escp_drake.robots.plant_problem import plant_problem
from escp_drake.robots.plant_system import load_plant
from escp_drake.sim.validation import validate
from small_models import chain as _chain


SRDF = """<?xml version="1.0"?>
<robot name="chain"><disable_collisions link1="base" link2="link2" reason="Never"/></robot>
"""


@pytest.fixture()
def files(tmp_path):
    (tmp_path / "close.urdf").write_text(_chain(0.05))  # 1 cm apart: inside the 2 cm margin
    (tmp_path / "overlap.urdf").write_text(_chain(0.06))  # 1 cm of overlap
    (tmp_path / "chain.srdf").write_text(SRDF)
    return tmp_path


def test_an_always_close_pair_refuses_every_configuration_and_names_the_pair(files):
    model = load_plant(str(files / "close.urdf"))
    with pytest.raises(
        ValueError, match=r"start_q .* within the margin: link 'base' .* and link 'link2' .* 0\.0100 m apart"
    ):
        plant_problem(model, "kinematic", [0.0, 0.0], [1.0, -1.0], 4.0, 20, bounds=1.0)
    model = load_plant(str(files / "overlap.urdf"))
    with pytest.raises(ValueError, match=r"start_q .* is in collision: .* overlap by 0\.0100 m"):
        plant_problem(model, "kinematic", [0.0, 0.0], [1.0, -1.0], 4.0, 20, bounds=1.0)


@pytest.mark.parametrize("how", ["srdf", "auto"])
def test_a_filtered_pair_is_never_checked_by_the_planner_nor_by_the_replay(files, how):
    kwargs = {"srdf": str(files / "chain.srdf")} if how == "srdf" else {"auto_filter": True}
    model = load_plant(str(files / "overlap.urdf"), **kwargs)
    assert model.filters == [("base", "link2")]
    assert len(model.collision.query().inspector().GetCollisionCandidates()) == 0
    problem = plant_problem(model, "kinematic", [0.0, 0.0], [1.0, -1.0], 4.0, 20, bounds=1.0)
    result = solve(problem)
    assert result.converged
    report = validate(problem, result, model)  # the Simulator's own diagram: the same filter
    assert report.passed, report.failures
    assert report.min_signed_distance is None or report.min_signed_distance >= 0.0


def test_the_auto_filter_keeps_pairs_that_are_only_sometimes_close(tmp_path):
    """Two links that meet only at some angles are not 'always close': not filtered."""
    # j2's axis 0.2 m out along x, link2's sphere 0.09 m back towards the base: 1 cm from the base's
    # sphere at j2 = 0, some 15 cm at j2 = 2
    urdf = _chain(0.05).replace('<origin xyz="0 0 0.11"/>', '<origin xyz="-0.09 0 0"/>')
    urdf = urdf.replace(
        '<parent link="link1"/><child link="link2"/>',
        '<parent link="link1"/><child link="link2"/><origin xyz="0.2 0 0"/>',
    )
    (tmp_path / "swing.urdf").write_text(urdf)
    assert load_plant(str(tmp_path / "swing.urdf"), auto_filter=True).filters == []


def test_an_srdf_naming_an_unknown_link_is_named(files):
    (files / "bad.srdf").write_text(SRDF.replace('link2="link2"', 'link2="gripper"'))
    with pytest.raises(ValueError, match=r"the plant has no link 'gripper'"):
        load_plant(str(files / "close.urdf"), srdf=str(files / "bad.srdf"))
    with pytest.raises(ValueError, match=r"srdf = .* is not a file"):
        load_plant(str(files / "close.urdf"), srdf=str(files / "none.srdf"))


@pytest.mark.parametrize("flags", [["--auto-filter"], ["--srdf", "chain.srdf"]])
def test_plan_takes_the_filters_and_lists_them(files, capsys, flags):
    from escp_drake.cli import main

    flags = [str(files / f) if f.endswith(".srdf") else f for f in flags]
    args = ["plan", str(files / "close.urdf"), "--goal-q", "1,-1", "--bounds", "1", "--horizon", "4", "--knots", "20"]
    assert main(args) == 2 and "within the margin" in capsys.readouterr().err
    assert main(args + flags) == 0
    assert "collision filters 1 link pairs never checked: base/link2" in capsys.readouterr().out
