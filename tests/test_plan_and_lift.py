"""apps/plan_and_lift.py end to end on fixture pre-grasps: report, picture, exit status."""

import json
from pathlib import Path

import pytest

from mgdrake.pipeline.run import MakePipelineScene, SceneRequest
from mgdrake.pipeline.user_meshes import AUTO_SIZE

from conftest import LoadApp

plan_and_lift = LoadApp("plan_and_lift")

FIXTURE = Path(__file__).with_name("data") / "pregrasps_small.yaml"


def test_plan_and_lift_from_saved_pregrasps_writes_report_and_picture(tmp_path):
    report, png = tmp_path / "run.json", tmp_path / "run.png"
    html = tmp_path / "run.html"
    code = plan_and_lift.main(["--pregrasps", str(FIXTURE), "--report", str(report),
                               "--png", str(png), "--html", str(html), "--seed", "0"])
    assert code == 0
    data = json.loads(report.read_text())
    assert set(data) >= {"success", "object_heights_m", "pregrasp", "reach", "timings_s", "seed"}
    assert data["reach"]["planned"] and data["reach"]["plan_time_s"] > 0
    assert set(data["timings_s"]) == {"sample", "optimize", "plan", "simulate", "total"}
    assert {"commit", "dirty", "machine", "date"} <= set(data["provenance"])
    heights = list(data["object_heights_m"].values())
    # The fixture's cube grasp lifts on the arm (exit 0 means it did): a guard on the lift.
    assert data["success"] and all(h >= 0.10 for h in heights)
    assert data["reach"]["max_object_displacement_mm"] < 10.0
    assert png.stat().st_size > 10_000
    page = html.read_text()
    assert page.startswith("<!DOCTYPE html>") and "meshcat" in page.lower()


def test_plan_and_lift_rejects_unknown_objects_with_exit_status_2(tmp_path, capsys):
    report = tmp_path / "bad.json"
    code = plan_and_lift.main(["--objects", "duck,no_such_object", "--report", str(report)])
    assert code == 2
    assert "no_such_object" in capsys.readouterr().err
    assert json.loads(report.read_text())["success"] is False


def test_a_user_mesh_too_large_for_the_hand_is_rescaled_with_a_warning(tmp_path):
    import trimesh
    path = tmp_path / "crate.stl"
    trimesh.creation.box([0.2, 0.1, 0.08]).export(path)
    warnings = []
    request = SceneRequest(objects=[str(path), "cube"])
    scene = MakePipelineScene(request, seed=0, warn=warnings.append)
    assert any("rescaling it to 7 cm" in w for w in warnings)
    assert scene.Specs()[0].extent == pytest.approx(AUTO_SIZE)
    # An explicit scale is used as given (0.4 x 20 cm = 8 cm).
    request.scale = 0.4
    assert MakePipelineScene(request, seed=0).Specs()[0].extent == pytest.approx(0.08)


def test_an_object_30_cm_across_is_a_clear_error(tmp_path, capsys):
    import trimesh
    path = tmp_path / "table_lamp.stl"
    trimesh.creation.box([0.3, 0.1, 0.1]).export(path)
    code = plan_and_lift.main(["--objects", f"{path},cube"])
    assert code == 2
    err = capsys.readouterr().err
    assert "30" in err and "--scale" in err and "Traceback" not in err


def test_the_diffusion_sampler_without_a_checkpoint_is_a_clear_error(tmp_path, capsys):
    code = plan_and_lift.main(["--sampler", "diffusion", "--diffusion-checkpoint",
                               str(tmp_path / "no_checkpoint"), "--report",
                               str(tmp_path / "r.json")])
    assert code == 2
    assert "checkpoint" in capsys.readouterr().err.lower()


def test_a_user_mesh_by_path_runs_the_whole_pipeline(tmp_path):
    # DFC, the program, the reach and the lift on a mesh file that is not in the registry.
    import trimesh
    path = tmp_path / "userbox.stl"
    trimesh.creation.box([0.05, 0.04, 0.04]).export(path)
    report = tmp_path / "user.json"
    code = plan_and_lift.main(["--objects", f"{path},cube", "--no-cameras", "--arm-trials", "1",
                               "--rounds", "1", "--report", str(report)])
    assert code in (0, 1)  # it ran: 0 lifted both, 1 dropped one (a result, not an error)
    data = json.loads(report.read_text())
    assert data["success"] == (code == 0) and len(data["trials"]) == 1
    assert set(data["object_heights_m"]) == {"userbox", "cube"}
    assert data["reach"]["planned"] and data["pregrasp"]["PN_mm"] < 1.0
    assert data["timings_s"]["sample"] > 0


def test_a_named_scenario_with_overrides_and_bad_scenarios_are_clear_errors(tmp_path, capsys):
    scenario = plan_and_lift._Scenario(plan_and_lift._Parser().parse_args(
        ["--scenario_name", "ThreeObjects", "--scenario_text", "{selection: {rounds: 4}}",
         "--seed", "7", "--no-cameras"]))
    assert scenario.scene.num_objects == 3 and scenario.selection.rounds == 4
    assert scenario.seed == 7 and not scenario.lift.cameras
    for argv, message in ((["--scenario_name", "Nope"], "it has: Default"),
                          (["--scenario_file", str(tmp_path / "none.yaml")], "no pipeline"),
                          (["--scenario_text", "{selection: {arm_trial: 1}}"], "arm_trial"),
                          (["--scenario_text", "{acquisition: {mode: peek}}"], "look_again")):
        assert plan_and_lift.main(argv) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err
