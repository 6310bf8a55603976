"""``escp-drake bench mbm``: MotionBenchMaker problems (two of them, in tests/data/mbm with their
source) read, solved, validated on the plant, and summarised per scene."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from escp_drake.benchmark.mbm import _welded_model, default_source, list_problems
from escp_drake.cli import main

DATA = Path(__file__).resolve().parents[1] / "data" / "mbm"
PROBLEMS = DATA / "problems"


def test_problems_are_listed_by_scene_and_name_and_the_model_found_beside_them(tmp_path: Path) -> None:
    problems = list_problems(str(PROBLEMS), 5)
    assert [(p.scene, p.index) for p in problems] == [("box_panda", 1), ("table_pick_panda", 1)]
    assert all(Path(p.request_file).name == "request0001.yaml" for p in problems)
    source = default_source(str(PROBLEMS), None, None)
    assert source.model == str(DATA / "panda_spherized.urdf") and source.srdf == str(DATA / "panda.srdf")
    with pytest.raises(ValueError, match="holds no MBM scene folder"):
        list_problems(str(tmp_path), 1)
    with pytest.raises(ValueError, match="is not a folder"):
        list_problems(str(tmp_path / "nowhere"), 1)
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "scene0001.yaml").write_text("world: {}\n")
    with pytest.raises(ValueError, match="has no request0001.yaml"):
        list_problems(str(tmp_path), 1)
    with pytest.raises(ValueError, match="panda_spherized.urdf is not there"):
        default_source(str(tmp_path), None, None)


def test_a_moving_finger_is_welded_at_the_start_value(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("ESCP_DRAKE_CACHE", str(tmp_path / "cache"))
    tree = ET.parse(DATA / "panda_spherized.urdf")
    joint = next(j for j in tree.getroot().iter("joint") if j.get("name") == "panda_finger_joint1")
    joint.set("type", "prismatic")
    ET.SubElement(joint, "limit", lower="0", upper="0.04", effort="20", velocity="0.2")
    model = tmp_path / "panda.urdf"
    tree.write(model)
    welded = _welded_model(str(model), {"panda_finger_joint1": 0.03, "panda_joint1": 0.5})
    assert Path(welded).parent != tmp_path  # into the package's cache, not beside the user's file
    out = next(j for j in ET.parse(welded).getroot().iter("joint") if j.get("name") == "panda_finger_joint1")
    assert out.get("type") == "fixed" and out.find("limit") is None
    before = np.array([float(v) for v in joint.find("origin").get("xyz").split()])
    after = np.array([float(v) for v in out.find("origin").get("xyz").split()])
    np.testing.assert_allclose(after - before, [0.0, 0.03, 0.0])  # along the joint's axis (0 1 0)
    arm = next(j for j in ET.parse(welded).getroot().iter("joint") if j.get("name") == "panda_joint1")
    assert arm.get("type") == "revolute"  # the planning group's joints move


@pytest.mark.slow
def test_bench_mbm_solves_validates_and_names_each_problem(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    assert main(["bench", "mbm", "--problems", str(PROBLEMS), "--trials", "1", "--jobs", "2", "--out", str(out)]) == 0
    records = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    assert sorted((r["scene"], r["problem"]) for r in records) == [("box_panda", 1), ("table_pick_panda", 1)]
    for r in records:
        assert r["method"] == "escp" and r["success"], r["message"]
        assert r["min_signed_distance"] >= 0.0 and r["build_time_s"] > 0.0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenes"]["box_panda"]["escp"]["successes"] == 1
    assert "Per scene" in (out / "summary.md").read_text()
    # the peers need a robot's own instance fields: refused before any work
    assert (
        main(["bench", "mbm", "--problems", str(PROBLEMS), "--methods", "trajopt", "--out", str(tmp_path / "b")]) == 2
    )
    assert "escp only" in capsys.readouterr().err
    assert main(["bench", "spacecraft", "--problems", str(PROBLEMS), "--out", str(tmp_path / "c")]) == 2


@pytest.mark.parametrize(
    "file, change, says",
    [
        ("box_panda/request0001.yaml", ("panda_joint3", "panda_joint9"), "no start or goal for \\['panda_joint3'\\]"),
        ("box_panda/scene0001.yaml", (None, "world: [unclosed"), "is not YAML"),
        ("box_panda/scene0001.yaml", (None, "- a\n- b\n"), "the top level must be a mapping"),
        (
            "table_pick_panda/request0001.yaml",
            (
                "      - joint_name: panda_joint7",
                "      - joint_name: elbow\n        position: 0.1\n      - joint_name: panda_joint7",
            ),
            "lacks: \\['elbow'\\]",
        ),
        ("srdf", (None, "not: [xml"), "is not XML"),
    ],
)
def test_bench_mbm_refuses_a_bad_input_file_before_any_trial(tmp_path: Path, capsys, file, change, says) -> None:
    """An input error is the user's: the run stops at once (exit 2), naming the file, and writes nothing."""
    import shutil

    shutil.copytree(PROBLEMS, tmp_path / "problems")
    srdf = tmp_path / "panda.srdf"
    shutil.copy(DATA / "panda.srdf", srdf)
    target = srdf if file == "srdf" else tmp_path / "problems" / file
    old, new = change
    target.write_text(new if old is None else target.read_text().replace(old, new))
    args = ["bench", "mbm", "--problems", str(tmp_path / "problems"), "--model", str(DATA / "panda_spherized.urdf")]
    args += ["--srdf", str(srdf), "--trials", "1", "--out", str(tmp_path / "out")]
    assert main(args) == 2
    assert len(__import__("re").findall(says, capsys.readouterr().err)) == 1
    assert not (tmp_path / "out" / "results.jsonl").exists()
