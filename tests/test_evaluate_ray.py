"""The evaluations and the pre-grasp program on Ray tasks: the local results.

One Ray instance (2 CPUs, 127.0.0.1 only: conftest's ``ray_cluster``) serves the module.
``apps/evaluate.py --lift --ray-address ADDR`` must report what the local run reports, and
``OptimizePreGrasps`` on a ``RayExecutor`` (the program over a dataset, ``--optimize`` and
``--pregrasp``) and ``EvaluateEndToEnd``'s scenes the same results, in order, as in this
process. Skipped without ray.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import PREGRASPS_SMALL, LoadApp
from mgdrake.executor import LOCAL_RAY
from mgdrake.grasp.pregrasp import LoadPreGrasps, PreGrasp
from mgdrake.grasp.program import OptimizePreGrasps, ProgramConfig

PROGRAM_START = Path(__file__).parent / "data" / "program_start.yaml"


def _Lift(out: Path, *extra: str) -> dict:
    """lift.json of two fixture pre-grasps lifted once each by the squeeze controller, less
    what differs between runs (times, worker count, provenance)."""
    assert LoadApp("evaluate").main([
        "--lift", "--controller", "squeeze", "--pregrasps", str(PREGRASPS_SMALL), "--limit",
        "2", "--trials", "1", "--out", str(out), *extra]) == 0
    report = json.loads((out / "lift.json").read_text())
    timing = {"seconds", "build_seconds", "sim_seconds_per_episode", "build_seconds_per_episode"}
    report["side_by_side"] = [{k: v for k, v in s.items() if k not in timing}
                              for s in report["side_by_side"]]
    report["protocol"].pop("workers")
    report["episodes_detail"] = [{k: v for k, v in e.items() if k not in timing}
                                 for e in report["episodes_detail"]]
    return {k: v for k, v in report.items()
            if k not in timing | {"wall_seconds", "provenance"}}


def test_the_lift_evaluation_on_ray_reports_what_the_local_run_does(tmp_path, ray_cluster):
    local = _Lift(tmp_path / "local", "--workers", "1")
    ray = _Lift(tmp_path / "ray", "--workers", "2", "--ray-address", ray_cluster)
    assert local["episodes"] == 2 and local["mean_min_height_m"] > 0
    assert ray == local


def test_the_program_on_ray_returns_the_local_results_in_order(ray_cluster):
    from mgdrake.ray_executor import RayExecutor
    start = LoadPreGrasps(PROGRAM_START)[0]
    bad = PreGrasp.from_yaml(start.to_yaml())
    bad.palm_translation = [float("nan")] * 3
    config = ProgramConfig(attraction_thresholds=[0.001])
    local = OptimizePreGrasps([bad, start], config=config)  # in this process
    with RayExecutor(LOCAL_RAY, workers=2) as executor:
        ray = OptimizePreGrasps([bad, start], config=config, executor=executor)
    assert [r.status for r in ray] == [r.status for r in local] == ["invalid_start", "solved"]
    np.testing.assert_array_equal(ray[1].pregrasp.q, local[1].pregrasp.q)
    assert ray[1].pregrasp.metrics == local[1].pregrasp.metrics


def test_end_to_end_scenes_on_ray_come_back_as_the_local_ones(ray_cluster):
    """Two scenes whose ten Langevin steps accept nothing (cheap: each fails at the
    proposal): the same scene records, in order, from Ray tasks as from this process."""
    from mgdrake.evaluation.end_to_end import EndToEndConfig, EvaluateEndToEnd
    from mgdrake.pipeline.run import LoadPipelineScenario
    from mgdrake.ray_executor import RayExecutor
    pipeline = LoadPipelineScenario(
        "EndToEnd", text="{proposal: {batch_size: 4, steps: 10, refine_steps: 2}}")
    config = EndToEndConfig(settings=["Syn-Pl"], num_scenes=2, trials=1, pipeline=pipeline)

    def Scenes(report: dict) -> list[dict]:
        return [{k: v for k, v in s.items() if k != "timings_s"} for s in report["scenes"]]

    local = Scenes(EvaluateEndToEnd(config, progress=lambda line: None))
    with RayExecutor(LOCAL_RAY, workers=2) as executor:
        ray = Scenes(EvaluateEndToEnd(config, progress=lambda line: None, executor=executor))
    assert [s["index"] for s in local] == [0, 1] and local[0]["stage"] == "propose"
    assert ray == local


def test_a_tasks_own_error_reaches_the_driver_as_itself(ray_cluster):
    """What a task raises is its result (not retried): the caller sees the exception's own
    type, as with the local pool, so the apps' one-line errors stay the same on Ray."""
    from mgdrake.dataset.store import DatasetError, ValidateTaskKey
    from mgdrake.ray_executor import RayExecutor
    with RayExecutor(LOCAL_RAY, workers=2) as executor:
        results = executor.Map(ValidateTaskKey, ["cube_s0_b0", "../escape"])
        assert next(results) == "cube_s0_b0"
        with pytest.raises(DatasetError, match="invalid task key") as e:
            next(results)
    assert type(e.value) is DatasetError
