"""The lift evaluation: paired perturbations, the process pool, lift.json and the CLI."""

import json
from pathlib import Path

import numpy as np
import pytest

from mgdrake.evaluation.lift import EvaluationConfig, EvaluationError, MakeEpisodeTasks
from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.lifting.controller_config import (
    SMOKE_TEST_CHECKPOINT,
    STUDENT_CHECKPOINT,
    TEACHER_CHECKPOINT,
)
from mgdrake.lifting.perturbation import PerturbationConfig, SamplePerturbation

from conftest import LoadApp

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "tests" / "data" / "pregrasps_small.yaml"
evaluate_app = LoadApp("evaluate")


def test_perturbations_are_seeded_within_range_and_shared_by_controllers():
    config = PerturbationConfig(position_noise_m=0.005, friction_range=[0.7, 1.2],
                                mass_scale_range=[0.7, 1.3])
    a = SamplePerturbation(config, 2, seed=3)
    assert a == SamplePerturbation(config, 2, seed=3)
    assert np.linalg.norm(a.offsets_m, axis=1).max() <= 0.005
    assert all(0.7 <= f <= 1.2 for f in a.friction)
    assert all(0.7 <= m <= 1.3 for m in a.mass_scale)
    pregrasps = LoadPreGrasps(FIXTURE)[:2]
    tasks = MakeEpisodeTasks(pregrasps, EvaluationConfig(controllers=["direct", "squeeze"],
                                                         trials=3))
    assert len(tasks) == 2 * 2 * 3
    direct, squeeze = tasks[:6], tasks[6:]
    assert [t.perturbation for t in direct] == [t.perturbation for t in squeeze]
    assert direct[0].perturbation != direct[1].perturbation
    with pytest.raises(EvaluationError, match="unknown controller"):
        MakeEpisodeTasks(pregrasps, EvaluationConfig(controllers=["grab"]))


def test_cli_writes_lift_json_and_chart(tmp_path, capsys):
    code = evaluate_app.main(["--lift", "--controller", "direct,squeeze", "--pregrasps",
                              str(FIXTURE), "--limit", "1", "--trials", "1", "--workers", "1",
                              "--out", str(tmp_path)])
    assert code == 0
    report = json.loads((tmp_path / "lift.json").read_text())
    for key in ("controller", "episodes", "success_rate", "mean_min_height_m", "seconds"):
        assert key in report
    assert report["controller"] == "direct" and report["episodes"] == 1
    assert [s["controller"] for s in report["side_by_side"]] == ["direct", "squeeze"]
    assert report["side_by_side"][1]["success_rate"] == 1.0  # the fixture cube lifts
    assert report["protocol"]["perturbation"]["friction_range"] == [0.7, 1.2]
    assert {"commit", "dirty", "machine", "date"} <= set(report["provenance"])
    assert (tmp_path / "lift.png").stat().st_size > 1000
    assert json.loads(capsys.readouterr().out)["squeeze"]["episodes"] == 1


def test_cli_reports_bad_input(tmp_path, capsys):
    assert evaluate_app.main(["--lift", "--pregrasps", str(tmp_path / "missing.yaml"),
                              "--out", str(tmp_path)]) == 2
    assert "does not exist" in capsys.readouterr().err


def _DualObjectFixture(tmp_path) -> Path:
    from mgdrake.grasp.pregrasp import SavePreGrasps
    path = tmp_path / "dual.yaml"
    SavePreGrasps(path, [p for p in LoadPreGrasps(FIXTURE) if len(p.scene.objects) == 2][:1])
    return path


def test_cli_runs_the_policy_beside_the_controllers(tmp_path, capsys):
    out = tmp_path / "out"
    code = evaluate_app.main(["--lift", "--controller", "squeeze,model_based,policy",
                              "--policy-checkpoint", str(SMOKE_TEST_CHECKPOINT),
                              "--pregrasps", str(_DualObjectFixture(tmp_path)), "--trials", "1",
                              "--workers", "1", "--out", str(out)])
    assert code == 0
    report = json.loads((out / "lift.json").read_text())
    assert [s["controller"] for s in report["side_by_side"]] == [
        "squeeze", "model_based", "policy"]
    policy = report["side_by_side"][2]
    assert policy["episodes"] == 1 and policy["errors"] == 0
    assert 0.0 <= policy["success_rate"] <= 1.0 and np.isfinite(policy["mean_min_height_m"])
    detail = [e for e in report["episodes_detail"] if e["controller"] == "policy"]
    assert len(detail) == 1 and len(detail[0]["lift_heights_m"]) == 2
    assert report["protocol"]["policy_checkpoint"].endswith("checkpoints/lift_policy/teacher")
    assert json.loads(capsys.readouterr().out)["policy"]["episodes"] == 1


def test_policy_tasks_are_picklable_and_a_missing_checkpoint_stops_the_cli(tmp_path, capsys):
    import pickle
    tasks = MakeEpisodeTasks(LoadPreGrasps(FIXTURE)[:1], EvaluationConfig(
        controllers=["direct", "policy"], trials=1,
        policy_checkpoint=str(SMOKE_TEST_CHECKPOINT)))
    assert [t.controller.controller for t in tasks] == ["direct", "policy"]
    assert pickle.loads(pickle.dumps(tasks[1])).policy_checkpoint == tasks[1].policy_checkpoint
    assert evaluate_app.main(["--lift", "--controller", "direct,policy", "--pregrasps",
                              str(FIXTURE), "--limit", "1", "--trials", "1", "--workers", "1",
                              "--policy-checkpoint", str(tmp_path / "nothing"),
                              "--out", str(tmp_path / "out")]) != 0
    err = capsys.readouterr().err
    assert "policy" in err and "config.yaml is missing" in err
    assert not (tmp_path / "out" / "lift.json").exists()


def test_the_policy_is_the_vision_student_by_default_and_needs_the_cameras(tmp_path, capsys):
    assert EvaluationConfig().policy_checkpoint == str(STUDENT_CHECKPOINT)
    with pytest.raises(EvaluationError, match="needs the scene point cloud: run with --cameras"):
        MakeEpisodeTasks(LoadPreGrasps(FIXTURE)[:1], EvaluationConfig(controllers=["policy"]))
    assert evaluate_app.main(["--lift", "--controller", "policy", "--pregrasps", str(FIXTURE),
                              "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("evaluate: error: ") and "student" in err and "--cameras" in err
    tasks = MakeEpisodeTasks(LoadPreGrasps(FIXTURE)[:1], EvaluationConfig(
        controllers=["policy"], trials=1, cameras=True))
    assert tasks[0].policy_checkpoint == str(STUDENT_CHECKPOINT.resolve())


def test_the_teacher_and_a_policy_run_side_by_side_from_their_own_checkpoints(tmp_path):
    tasks = MakeEpisodeTasks(LoadPreGrasps(FIXTURE)[:1], EvaluationConfig(
        controllers=["model_based", "teacher", "policy"], trials=2,
        policy_checkpoint=str(SMOKE_TEST_CHECKPOINT)))
    assert [t.label for t in tasks] == ["model_based"] * 2 + ["teacher"] * 2 + ["policy"] * 2
    teacher, policy = tasks[2], tasks[4]
    assert teacher.controller.controller == policy.controller.controller == "policy"
    assert teacher.policy_checkpoint == str(TEACHER_CHECKPOINT.resolve())
    assert policy.policy_checkpoint.endswith("checkpoints/lift_policy/teacher")
    assert teacher.perturbation == policy.perturbation  # paired comparisons
    out = tmp_path / "out"
    assert evaluate_app.main(["--lift", "--controller", "teacher", "--pregrasps",
                              str(_DualObjectFixture(tmp_path)), "--trials", "1",
                              "--workers", "1", "--out", str(out)]) == 0
    report = json.loads((out / "lift.json").read_text())
    assert report["controller"] == "teacher" and report["episodes"] == 1
    assert report["errors"] == 0
    assert report["protocol"]["teacher_checkpoint"].endswith("teacher_residual")
    # A student checkpoint given as the teacher is refused.
    from mgdrake.lifting.policy import LiftPolicy, PolicyConfig, SavePolicyCheckpoint
    SavePolicyCheckpoint(tmp_path / "student", policy=LiftPolicy(PolicyConfig(
        variant="student", hidden_sizes=[8])))
    with pytest.raises(EvaluationError, match="holds a 'student' policy"):
        MakeEpisodeTasks(LoadPreGrasps(FIXTURE)[:1], EvaluationConfig(
            controllers=["teacher"], teacher_checkpoint=str(tmp_path / "student"),
            cameras=True))


def test_a_directory_of_pregrasp_files_is_read_in_name_order(tmp_path):
    from mgdrake.dataset.sources import LoadPreGraspsFrom
    from mgdrake.grasp.pregrasp import PreGraspError, SavePreGrasps
    fixture = LoadPreGrasps(FIXTURE)
    SavePreGrasps(tmp_path / "b.yaml", fixture[2:4])
    SavePreGrasps(tmp_path / "a.yaml", fixture[:2])
    (tmp_path / "a.json").write_text("{}")  # side files (an end-to-end cache) are ignored
    loaded = LoadPreGraspsFrom(tmp_path)
    assert [p.X_WH.translation().tolist() for p in loaded] == [
        p.X_WH.translation().tolist() for p in fixture[:4]]
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(PreGraspError, match="manifest.json"):
        LoadPreGraspsFrom(empty)
