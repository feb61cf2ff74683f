"""Floating hand versus arm on the same pre-grasps: the transfer benchmark's scenes and runs.

The same pre-grasp is executed (a) on the floating hand placed at it (the lifting protocol)
and (b) as the UR10e's planned reach followed by the lift (``BuildLiftEpisode`` with a
reach prefix), each on the same trial perturbations, and each execution's per-phase funnel
(``systems.episode_funnel``) is recorded. ``benchmarks/bench_transfer.py`` runs it.
"""

from dataclasses import dataclass

import numpy as np

from systems.episode_funnel import PhaseFunnel, PhaseTimes, RecordEpisode

# Scene seeds of the transfer benchmark: evaluation scenes are never used to tune a fix;
# tuning scenes are (neither set overlaps the end-to-end evaluation's or Grasp'Em's seeds).
EVALUATION_SEED_OFFSET = 500_000
TUNING_SEED_OFFSET = 600_000


@dataclass
class TransferTask:
    """One scene of the transfer benchmark (picklable, for a worker process).

    Attributes:
        index: the scene's index.
        objects: its objects.
        scene_seed: its placement and proposal seed.
        trials: perturbed trials (after the unperturbed one).
        seed: seeds the perturbations.
        cache_dir: where each scene's proposals are saved (and reused).
        scenario_name: the pipeline scenario that proposes and plans the reach.
        scenario_text: YAML overrides of that scenario.
    """

    index: int
    objects: list[str]
    scene_seed: int
    trials: int
    seed: int
    cache_dir: str
    scenario_name: str = "FirstReachable"
    scenario_text: str = ""


def TransferTasks(*, num_scenes: int, trials: int, seed: int, cache_dir: str,
                  tuning: bool = False, scenario_text: str = "") -> list[TransferTask]:
    """Scenes of training pairs on seeds of their own (``tuning`` picks the tuning set)."""
    from mgdrake.diffusion.splits import SettingCombinations
    offset = TUNING_SEED_OFFSET if tuning else EVALUATION_SEED_OFFSET
    pairs = SettingCombinations("Gen-Pl")
    rng = np.random.default_rng([seed, offset])
    return [TransferTask(index=i, objects=list(pairs[int(rng.integers(len(pairs)))]),
                         scene_seed=offset + i, trials=trials, seed=seed,
                         cache_dir=cache_dir, scenario_text=scenario_text)
            for i in range(num_scenes)]


def RunTransferScene(task: TransferTask, progress=None) -> dict:
    """Proposes and plans the first reachable pre-grasp, then executes it on the floating
    hand and on the arm, unperturbed and in ``task.trials`` perturbed trials.

    Returns:
        {"index", "objects", "scene_seed", "stage", "error", "pregrasp", "reach_s",
        "trials": [{"perturbed", "floating": Funnel, "arm": Funnel}], "seconds"}.
    """
    import dataclasses
    import time
    from pathlib import Path

    from mgdrake.lifting.controller_config import LiftControllerConfig
    from mgdrake.lifting.perturbation import SamplePerturbation
    from mgdrake.pipeline.run import (
        CachedProposer,
        LoadPipelineScenario,
        MakePipelineScene,
        RunPipeline,
        ScenarioProposer,
    )
    from mgdrake.torch_threads import UseTorchThreads
    from systems.lift_episode import BuildLiftEpisode, ReachPrefix

    UseTorchThreads()
    start = time.perf_counter()
    quiet = progress or (lambda line: None)
    scenario = LoadPipelineScenario(task.scenario_name, text=task.scenario_text)
    scenario.scene.objects, scenario.scene.num_objects = list(task.objects), None
    scenario.seed = task.scene_seed
    out = {"index": task.index, "objects": task.objects, "scene_seed": task.scene_seed,
           "stage": "scene", "error": "", "trials": []}
    scene = MakePipelineScene(scenario.scene, seed=scenario.seed, warn=quiet)
    cache = Path(task.cache_dir) / f"scene_{task.index:03d}_{task.scene_seed}"
    propose = CachedProposer(ScenarioProposer(scenario, scene, progress=quiet),
                             cache=lambda round_: cache.with_name(f"{cache.name}_r{round_}.yaml"),
                             progress=quiet)
    report = RunPipeline(scenario, scene=scene, propose=propose, perturbations=[],
                         progress=quiet)
    out.update(stage=report.stage, error=report.error, pregrasp=report.pregrasp)
    if report.stage != "done":
        out["seconds"] = time.perf_counter() - start
        return out
    reach = report.executed
    out["reach_s"] = reach.timed.duration
    pregrasp = reach.pregrasp
    floating = LiftControllerConfig()
    arm = dataclasses.replace(floating, lift_height_m=scenario.lift.lift_height_m)
    perturbations = [None] + [
        SamplePerturbation(scenario.perturbation, len(scene.objects),
                           seed=[task.seed, task.scene_seed, k]) for k in range(task.trials)]
    for perturbation in perturbations:
        trial = {"perturbed": perturbation is not None}
        for hand, controller, prefix in (
                ("floating", floating, None),
                ("arm", arm, ReachPrefix(planning=reach.planning, timed=reach.timed))):
            episode = BuildLiftEpisode(pregrasp=pregrasp, hand=hand, controller=controller,
                                       perturbation=perturbation, reach=prefix)
            phases = PhaseTimes(approach_end_s=prefix.timed.duration if prefix else 0.0,
                                lift_start_s=episode.start_s, squeeze_s=controller.squeeze_s,
                                lift_s=controller.lift_s, end_s=episode.end_s)
            trial[hand] = dataclasses.asdict(PhaseFunnel(RecordEpisode(episode), pregrasp,
                                                         phases))
        out["trials"].append(trial)
        quiet(f"scene {task.index}: floating {trial['floating']['success']}, "
              f"arm {trial['arm']['success']}")
    out["seconds"] = time.perf_counter() - start
    return out
