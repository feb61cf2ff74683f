"""Open-loop replay against the closed-loop run, on the transfer benchmark's scenes.

The sim-to-real question of a pre-computed trajectory, asked in simulation: a scene's
pipeline run (the ``FirstReachable`` scenario by default, proposals cached as in
``mgdrake.evaluation.transfer``) executes its reach and closed-loop lift unperturbed and in
``task.trials`` trials under the lifting protocol; the unperturbed run is exported
(``mgdrake.pipeline.export``) and replayed open-loop (``mgdrake.pipeline.replay``) on the
same perturbations. ``benchmarks/bench_replay.py`` runs it.
"""

import dataclasses
import time

from mgdrake.evaluation.transfer import TransferScene, TransferTask, TrialPerturbations
from mgdrake.pipeline.replay import ReplayTrajectory
from mgdrake.pipeline.run import RunPipeline
from mgdrake.torch_threads import UseTorchThreads


def RunReplayScene(task: TransferTask, progress=None) -> dict:
    """The closed-loop trials of one scene and the open-loop replays of its export.

    Returns:
        {"index", "objects", "scene_seed", "stage" ("done", or where the run or the export
        stopped: a refused export keeps the closed-loop trials, each with "replay": None),
        "error", "export" (the trajectory's summary), "trials": [{"perturbed",
        "closed_loop": {"success", "object_heights_m"}, "replay": {"success",
        "object_heights_m", "palm_tracking_error_mm"}}], "seconds"}.
    """
    UseTorchThreads()
    start = time.perf_counter()
    quiet = progress or (lambda line: None)
    scenario, scene, propose = TransferScene(task, progress=quiet)
    perturbations = TrialPerturbations(task, scenario)
    report = RunPipeline(scenario, scene=scene, propose=propose, perturbations=perturbations,
                         export_trajectory=True, progress=quiet)
    out = {"index": task.index, "objects": task.objects, "scene_seed": task.scene_seed,
           "stage": report.stage, "error": report.error, "export": report.trajectory_info,
           "trials": []}
    if report.stage == "done" and report.trajectory is None:
        out.update(stage="export", error=report.trajectory_info.get("error", ""))
    for perturbation, closed in zip(perturbations, report.trials):
        replayed = (None if report.trajectory is None
                    else ReplayTrajectory(report.trajectory, perturbation=perturbation))
        out["trials"].append({
            "perturbed": perturbation is not None,
            "closed_loop": {"success": closed.success,
                            "object_heights_m": closed.object_heights_m},
            "replay": None if replayed is None else {
                k: v for k, v in dataclasses.asdict(replayed).items()
                if k in ("success", "object_heights_m", "palm_tracking_error_mm")}})
        quiet(f"scene {task.index}: closed loop {closed.success}, replay "
              f"{replayed.success if replayed else 'not exported'}")
    out["seconds"] = time.perf_counter() - start
    return out
