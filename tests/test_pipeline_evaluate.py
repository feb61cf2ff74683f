"""The end-to-end evaluation (``mgdrake.evaluation.end_to_end``): scenes, failures, report."""

import json
from pathlib import Path

import numpy as np
import pytest

from mgdrake.diffusion.splits import HELD_OUT_PAIRS, IsTrainingCombination
from mgdrake.evaluation.end_to_end import (
    EndToEndConfig,
    EndToEndError,
    EvaluateEndToEnd,
    MakeSceneTasks,
    SceneRecordPath,
    SummarizeSetting,
    WriteEndToEndReport,
)
from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.lifting.perturbation import Perturbation
from mgdrake.objects import ObjectNames
from mgdrake.pipeline.reach import PlanFirstReachable
from mgdrake.pipeline.run import LoadPipelineScenario, SelectionRequest
from mgdrake.pipeline.simulate import SimulateReachAndLift

FIXTURE = Path(__file__).with_name("data") / "pregrasps_small.yaml"
OPENING = SelectionRequest().finger_opening  # the pipeline's default


def test_scene_tasks_follow_the_settings_and_the_seed():
    config = EndToEndConfig(settings=["Syn-Pl", "Syn-Com", "Gen-Geo"], num_scenes=6, seed=3)
    tasks = MakeSceneTasks(config)
    assert [t.objects for t in tasks] == [t.objects for t in MakeSceneTasks(config)]
    assert len({t.scene_seed for t in tasks}) == len(tasks) == 18
    held_out = {tuple(sorted(p)) for p in HELD_OUT_PAIRS}
    ood = set(ObjectNames(split="ood"))
    for t in tasks:
        assert len(t.objects) == 2
        if t.setting == "Syn-Pl":
            assert IsTrainingCombination(t.objects)
        elif t.setting == "Syn-Com":
            assert tuple(sorted(t.objects)) in held_out
        else:
            assert set(t.objects) <= ood
    other = MakeSceneTasks(EndToEndConfig(settings=["Syn-Pl"], num_scenes=6, seed=4))
    assert [t.objects for t in other] != [t.objects for t in tasks[:6]]


def test_procedural_rows_draw_distinct_procedural_pairs():
    config = EndToEndConfig(settings=["Syn-Geo-P", "Gen-Geo-P"], num_scenes=20, seed=0)
    tasks = MakeSceneTasks(config)
    procedural = set(ObjectNames(split="ood_procedural"))
    assert len(procedural) >= 100
    for t in tasks:
        assert len(set(t.objects)) == 2 and set(t.objects) <= procedural
    # Many pairs, not a few repeated: 20 draws from thousands of pairs.
    assert len({tuple(sorted(t.objects)) for t in tasks[:20]}) >= 18
    # Appending the procedural rows left the paper rows' draws as they were.
    assert [t.objects for t in MakeSceneTasks(EndToEndConfig(settings=["Syn-Geo"],
                                                             num_scenes=3, seed=0))] == [
        t.objects for t in MakeSceneTasks(EndToEndConfig(settings=["Syn-Geo", "Syn-Geo-P"],
                                                         num_scenes=3, seed=0))[:3]]


def test_a_later_range_of_scenes_is_the_same_scenes_and_records():
    full = EndToEndConfig(settings=["Syn-Geo-P"], num_scenes=6, seed=0)
    later = EndToEndConfig(settings=["Syn-Geo-P"], num_scenes=2, first_scene=4, seed=0)
    tasks, tail = MakeSceneTasks(full), MakeSceneTasks(later)
    assert [(t.index, t.objects, t.scene_seed) for t in tail] == [
        (t.index, t.objects, t.scene_seed) for t in tasks[4:]]
    # A scene's record does not depend on the range it was run in (it resumes either way).
    assert SceneRecordPath(tail[0], Path("r")) == SceneRecordPath(tasks[4], Path("r"))
    with pytest.raises(EndToEndError, match="scenes 999 to 1000"):
        EndToEndConfig(num_scenes=2, first_scene=999).Validate()


def test_three_object_scenes_draw_distinct_training_objects():
    tasks = MakeSceneTasks(EndToEndConfig(settings=["Syn-Pl"], num_objects=3, num_scenes=5))
    train = set(ObjectNames(split="train"))
    for t in tasks:
        assert len(set(t.objects)) == 3 and set(t.objects) <= train
    assert len({tuple(t.objects) for t in tasks}) > 1


def test_bad_requests_are_clear_errors():
    with pytest.raises(EndToEndError, match="unknown setting"):
        EndToEndConfig(settings=["Syn-Xx"]).Validate()
    with pytest.raises(EndToEndError, match="at least one scene"):
        EndToEndConfig(trials=0).Validate()
    with pytest.raises(EndToEndError, match="only the placement rows"):
        EndToEndConfig(settings=["Syn-Pl", "Syn-Com"], num_objects=3).Validate()
    with pytest.raises(EndToEndError, match="1 to 5"):
        EndToEndConfig(num_objects=6).Validate()


def test_a_failed_pipeline_counts_its_trials_as_failures_and_is_reported(tmp_path):
    # Ten Langevin steps accept nothing: the proposal fails, the scene's trials count as lost.
    pipeline = LoadPipelineScenario(
        "EndToEnd", text="{proposal: {batch_size: 4, steps: 10, refine_steps: 2}}")
    config = EndToEndConfig(settings=["Syn-Pl"], num_scenes=1, trials=3, pipeline=pipeline)
    evaluated = EvaluateEndToEnd(config, progress=lambda line: None)
    # The report says where it came from, stamped when the run began.
    assert {"commit", "dirty", "machine", "date"} <= set(evaluated["provenance"])
    result, = evaluated["scenes"]
    assert result["stage"] == "propose" and "no feasible pre-grasp" in result["error"]
    done = dict(result, stage="done", trials=[{"success": True, "object_heights_m": [0.2, 0.2],
                                               "max_object_displacement_mm": 1.0}] * 3,
                pregrasp={"Q1": 0.1, "Q1_ddg": 0.3, "PN_mm": 0.2,
                          "finger_positions": [0.0] * 22})
    summary = SummarizeSetting([result, done], trials=3)
    assert summary["trials"] == 6 and summary["successes"] == 3
    assert summary["success_rate"] == pytest.approx(0.5)
    assert summary["success_rate_of_reached"] == pytest.approx(1.0)
    assert summary["stages"] == {"propose": 1, "done": 1}
    # Liu et al.'s Q1 where the pre-grasps report it; the lineage's is absent here.
    assert summary["Q1_ddg_mean"] == pytest.approx(0.3) and summary["Q1_paper_mean"] is None
    report = {"config": {"pipeline": {"lift": {"controller": "model_based"}}, "seed": 0,
                         "trials": 3},
              "settings": {"Syn-Pl": summary}, "seconds": 1.0, "scenes": [result, done]}
    path = WriteEndToEndReport(tmp_path, report)
    assert json.loads(path.read_text())["settings"]["Syn-Pl"]["successes"] == 3
    table = (tmp_path / "end_to_end.md").read_text()
    assert "| Syn-Pl | 50.0 | 100.0 | 2 x 3 | propose 1 | 0.100 | — | 0.300 | 0.20 |" in table
    assert (tmp_path / "end_to_end.png").stat().st_size > 0


def test_a_rerun_reads_the_finished_scenes_and_a_changed_request_runs_anew(tmp_path,
                                                                           monkeypatch):
    from mgdrake.evaluation import end_to_end
    pipeline = LoadPipelineScenario(
        "EndToEnd", text="{proposal: {batch_size: 4, steps: 10, refine_steps: 2}, "
                         "selection: {rounds: 1}}")
    config = EndToEndConfig(settings=["Syn-Pl"], num_scenes=2, trials=2, pipeline=pipeline)
    records = tmp_path / "scenes"
    first = EvaluateEndToEnd(config, progress=lambda line: None, records_dir=records)
    assert len(list(records.glob("Syn-Pl_*.json"))) == 2
    assert all(s["provenance"]["commit"] == first["provenance"]["commit"]
               for s in first["scenes"])

    def NotRun(task):
        raise AssertionError(f"scene {task.index} ran again")

    monkeypatch.setattr(end_to_end, "_RunSceneInWorker", NotRun)
    lines = []
    again = EvaluateEndToEnd(config, progress=lines.append, records_dir=records)
    assert lines == [f"2 of 2 scenes read from {records}; running 0"]
    assert again["scenes"] == first["scenes"] and again["settings"] == first["settings"]
    # Another trial count changes every scene's result: nothing is reused.
    with pytest.raises(AssertionError, match="ran again"):
        EvaluateEndToEnd(EndToEndConfig(settings=["Syn-Pl"], num_scenes=2, trials=3,
                                        pipeline=pipeline),
                         progress=lambda line: None, records_dir=records)


def test_a_perturbed_trial_starts_from_the_moved_objects():
    pregrasps = [p for p in LoadPreGrasps(FIXTURE) if len(p.scene.objects) == 2]
    reach = PlanFirstReachable(pregrasps, finger_opening=OPENING, progress=lambda line: None)
    controller = LiftControllerConfig(lift_s=0.2, hold_s=0.0)
    nominal = SimulateReachAndLift(reach, controller=controller, cameras=False)
    shifted = Perturbation(offsets_m=[[0.0, 0.03], [0.0, 0.03]], yaws_deg=[0.0, 0.0],
                           friction=[0.8, 0.8], mass_scale=[1.0, 1.0])
    moved = SimulateReachAndLift(reach, controller=controller, cameras=False,
                                 perturbation=shifted)
    # The displacement is measured from where each trial put the objects: a 3 cm shift the
    # reach knows nothing about makes the hand hit them, where the planned scene does not.
    assert nominal.max_object_displacement_mm < 10.0
    assert moved.max_object_displacement_mm > nominal.max_object_displacement_mm
    assert not np.allclose(moved.heights_m, nominal.heights_m)
