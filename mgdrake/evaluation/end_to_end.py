"""End-to-end evaluation of the arm pipeline: paper Table II's execution column, reaching included.

For each setting (``SETTINGS``) and each of N scenes: draw an object combination of the
setting and a new placement, propose pre-grasps (DFC for the ``Syn-`` rows, the diffusion
sampler for the ``Gen-`` rows, then the Drake program and the trial-lift ranking), plan the
UR10e's reach and choose by unperturbed trials of reach and lift (``arm_trials``, with
proposal rounds, as ``apps/plan_and_lift.py``; 0: the first reachable one), then simulate the
reach and the lift K times under the lifting protocol's perturbations
(``mgdrake.lifting.perturbation``: objects moved after planning, randomised friction and
mass). Success is every object at least the success
height above its start at the end, as in ``apps/plan_and_lift.py``. A scene whose pipeline
fails (no pre-grasp, no reach) counts its K trials as failures: the rate is end to end.

With ``pregrasp_cache`` each scene's ranked proposals are saved (and reused by a later run
with the same proposal settings), so controllers and selection rules can be compared on the
same pre-grasps without sampling again.

Scenes are independent tasks (``SceneTask`` in, a dict out), run in spawned processes. The
scene seeds start at ``SCENE_SEED_OFFSET`` so that the placements differ from the seeds the
Grasp'Em dataset was synthesised with (unseen placements).

With ``records_dir`` each finished scene is written to its own file there as it comes back
(with the commit that made it), and a rerun of the same evaluation reads those instead of
running them again: a long evaluation resumes. A scene's file is keyed by everything that
changes its result (its objects and seed, the trials, the seed, the pipeline), so a changed
request runs its scenes anew. The code is not in the key: each file records its commit, and a
run after a code change that should not reuse them needs a new directory.

``WriteEndToEndReport`` writes ``end_to_end.json``, ``end_to_end.md`` and ``end_to_end.png``.
"""

import hashlib
import json
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from mgdrake.diffusion.splits import SettingCombinations
from mgdrake.errors import MgdrakeError, ScenarioError
from mgdrake.executor import Executor, GivenOrLocal
from mgdrake.grasp.metrics import DiversityDeg
from mgdrake.lifting.perturbation import SamplePerturbation
from mgdrake.objects import ObjectNames
from mgdrake.pipeline.run import (
    MAX_OBJECTS,
    CachedProposer,
    LoadPipelineScenario,
    MakePipelineScene,
    PipelineScenario,
    RunPipeline,
    ScenarioForScene,
    ScenarioProposer,
)
from mgdrake.provenance import RunProvenance, Stamped
from mgdrake.run_dir import AtomicWrite
from mgdrake.torch_threads import UseTorchThreads

# The paper's six rows, then the procedural out-of-domain pairs (``splits.ProceduralPairs``;
# appended, so that the rows before keep their seeds).
SETTINGS = ("Syn-Pl", "Syn-Com", "Syn-Geo", "Gen-Pl", "Gen-Com", "Gen-Geo", "Syn-Geo-P",
            "Gen-Geo-P")
SCENE_SEED_OFFSET = 100_000
# Table II of the paper (execution success, %; specialist / generalist where it gives two).
PAPER_SUCCESS = {"Syn-Pl": "68.34 / 44.13", "Syn-Com": "26.73", "Syn-Geo": "22.55",
                 "Gen-Pl": "40.20 / 30.24", "Gen-Com": "23.32", "Gen-Geo": "15.65"}


class EndToEndError(MgdrakeError, ValueError):
    """An end-to-end evaluation request is invalid."""


def _EndToEndPipeline():
    return LoadPipelineScenario("EndToEnd")


@dataclass
class EndToEndConfig:
    """What to evaluate.

    Attributes:
        settings: rows of ``SETTINGS``.
        num_scenes: scenes per setting.
        first_scene: the index of the first (the scenes before it are drawn and skipped,
            so scene i is the same scene whatever the range: e.g. 40 to evaluate on the
            scenes after those a fix was chosen on).
        num_objects: objects per scene; other than 2 only for the placement rows (Syn-Pl,
            Gen-Pl), whose scenes then draw distinct training objects (paper Sec. IV-E).
        trials: perturbed reach-and-lift simulations per scene (perturbation ranges:
            ``pipeline.perturbation``).
        seed: seed of the combinations, placements, samplers and perturbations.
        pipeline: the pipeline run on every scene (its scene, sampler and seed are set per
            scene: for the ``Syn-`` rows DFC, or its own sampler where that synthesises
            (``RowSampler``), the diffusion sampler for the ``Gen-`` rows);
            default: ``mgdrake/pipeline/scenarios.yaml``'s ``EndToEnd``.
        pregrasp_cache: directory of saved proposals ("": none).
        workers: parallel scene processes.
    """

    settings: list[str] = field(default_factory=lambda: ["Syn-Pl"])
    num_scenes: int = 10
    first_scene: int = 0
    num_objects: int = 2
    trials: int = 5
    seed: int = 0
    pipeline: PipelineScenario = field(default_factory=_EndToEndPipeline)
    pregrasp_cache: str = ""
    workers: int = 1

    def Validate(self) -> "EndToEndConfig":
        unknown = [s for s in self.settings if s not in SETTINGS]
        if unknown or not self.settings:
            raise EndToEndError(f"unknown setting(s) {unknown or self.settings}: use "
                                f"{', '.join(SETTINGS)}")
        if not 1 <= self.num_objects <= MAX_OBJECTS:
            raise EndToEndError(f"num_objects must be 1 to {MAX_OBJECTS}, got "
                                f"{self.num_objects}")
        if self.num_objects != 2 and any(not s.endswith("-Pl") for s in self.settings):
            raise EndToEndError(f"{self.num_objects} objects per scene: only the placement "
                                f"rows (Syn-Pl, Gen-Pl) are defined for other than pairs")
        if self.first_scene < 0 or self.first_scene + self.num_scenes > 1000:
            raise EndToEndError(f"scenes {self.first_scene} to "
                                f"{self.first_scene + self.num_scenes - 1}: each setting "
                                f"has scenes 0 to 999")
        if self.num_scenes < 1 or self.trials < 1:
            raise EndToEndError(f"need at least one scene and one trial, got "
                                f"{self.num_scenes} scenes x {self.trials} trials")
        try:
            self.pipeline.Validate()
        except ScenarioError as e:
            raise EndToEndError(f"pipeline: {e}") from e
        return self


@dataclass
class SceneTask:
    """One scene of one setting (picklable, so it can go to a worker process)."""

    setting: str
    index: int
    objects: list[str]
    scene_seed: int
    config: EndToEndConfig


def _Combination(setting: str, rng: np.random.Generator, num_objects: int = 2) -> list[str]:
    if num_objects != 2:  # placement rows only (Validate): distinct training objects
        return [str(n) for n in rng.choice(ObjectNames(split="train"), size=num_objects,
                                           replace=False)]
    combinations = SettingCombinations("Gen-" + setting.split("-", 1)[1])
    return list(combinations[int(rng.integers(len(combinations)))])


def MakeSceneTasks(config: EndToEndConfig) -> list[SceneTask]:
    """The scenes of every setting, drawn reproducibly from ``config.seed``."""
    config.Validate()
    tasks = []
    for s, setting in enumerate(config.settings):
        rng = np.random.default_rng([config.seed, SETTINGS.index(setting)])
        for i in range(config.first_scene + config.num_scenes):
            objects = _Combination(setting, rng, config.num_objects)  # drawn for every i
            if i < config.first_scene:
                continue
            tasks.append(SceneTask(setting=setting, index=i, objects=objects,
                                   scene_seed=SCENE_SEED_OFFSET + 1000 * s + i, config=config))
    return tasks


def _CachePath(task: SceneTask, scenario: PipelineScenario, round_: int = 0) -> Path:
    """The scene's proposal file, keyed by everything that changes the proposals."""
    proposal = scenario.proposal
    key = json.dumps([task.objects, task.scene_seed, proposal.sampler, proposal.batch_size,
                      proposal.steps, proposal.refine_steps, proposal.diffusion_checkpoint]
                     + ([round_] if round_ else [])
                     # (appended only where not 1, so that earlier caches keep their keys)
                     + ([f"min_lifting={proposal.min_lifting}"]
                        if proposal.min_lifting != 1 else []))
    digest = hashlib.sha1(key.encode()).hexdigest()[:12]
    return (Path(task.config.pregrasp_cache)
            / f"{task.setting}_{task.index:03d}_{digest}.yaml")


def SceneScenario(task: SceneTask) -> PipelineScenario:
    """The pipeline scenario of one scene: the config's, with this scene's objects, seed and
    sampler."""
    scenario = ScenarioForScene(task.config.pipeline, objects=task.objects,
                                seed=task.scene_seed)
    scenario.proposal.sampler = RowSampler(task.setting, scenario.proposal.sampler)
    return scenario


# Samplers that synthesise (DFC's Langevin chains), from random starts or diffusion samples.
SYNTHESIS_SAMPLERS = ("dfc", "diffusion+dfc")


def RowSampler(setting: str, configured: str) -> str:
    """The sampler a row runs: the ``Gen-`` rows the diffusion sampler; the ``Syn-`` rows
    the configured one where it synthesises (``SYNTHESIS_SAMPLERS``), else DFC.

    Args:
        setting: a row of ``SETTINGS``.
        configured: the pipeline scenario's ``proposal.sampler``.
    """
    if not setting.startswith("Syn"):
        return "diffusion"
    return configured if configured in SYNTHESIS_SAMPLERS else "dfc"


def RunScene(task: SceneTask, progress=None) -> dict:
    """Runs the pipeline on one scene with ``task.config.trials`` perturbed trials.

    Returns:
        {"setting", "index", "objects", "scene_seed", "stage" ("done", "scene", "propose"
        or "reach"), "error", "trials": [{"success", "object_heights_m",
        "max_object_displacement_mm"}], "pregrasp": {...metrics}, "timings_s", "rounds",
        "controller"}.
    """
    UseTorchThreads()
    config = task.config
    quiet = progress or (lambda line: None)
    out = {"setting": task.setting, "index": task.index, "objects": task.objects,
           "scene_seed": task.scene_seed, "stage": "scene", "error": "", "trials": [],
           "pregrasp": {}, "timings_s": {}}
    scenario = SceneScenario(task)
    try:
        scene = MakePipelineScene(scenario.scene, seed=scenario.seed, warn=quiet)
    except (MgdrakeError, ValueError) as e:
        out["error"] = str(e)
        return out
    propose = None
    if config.pregrasp_cache:
        propose = CachedProposer(ScenarioProposer(scenario, scene, progress=quiet),
                                 scene=scene,
                                 cache=lambda round_: _CachePath(task, scenario, round_),
                                 progress=quiet)
    perturbations = [SamplePerturbation(scenario.perturbation, len(task.objects),
                                        seed=[config.seed, task.scene_seed, k])
                     for k in range(config.trials)]
    report = RunPipeline(scenario, scene=scene, propose=propose, perturbations=perturbations,
                         progress=quiet)
    out.update(stage=report.stage, error=report.error, rounds=report.rounds,
               controller=report.controller, pregrasp=report.pregrasp,
               timings_s=report.timings_s, trials=[vars(t) for t in report.trials])
    return out


def _RunSceneInWorker(task: SceneTask) -> dict:
    try:
        return RunScene(task)
    except Exception as e:  # noqa: BLE001 - one broken scene must not lose the others
        return {"setting": task.setting, "index": task.index, "objects": task.objects,
                "scene_seed": task.scene_seed, "stage": "crash",
                "error": f"{type(e).__name__}: {e}\n{traceback.format_exc()}", "trials": [],
                "pregrasp": {}, "timings_s": {}}


def SummarizeSetting(scenes: list[dict], trials: int) -> dict:
    """Success over scenes x trials (failed pipelines count as failed trials), and causes."""
    successes = sum(t["success"] for s in scenes for t in s["trials"])
    done = [s for s in scenes if s["stage"] == "done"]
    stages = {}
    for s in scenes:
        stages[s["stage"]] = stages.get(s["stage"], 0) + 1
    q = [s["pregrasp"]["finger_positions"] for s in done]
    return {
        "scenes": len(scenes), "trials": len(scenes) * trials, "successes": int(successes),
        "success_rate": successes / max(1, len(scenes) * trials),
        "success_rate_of_reached": (successes / (len(done) * trials)) if done else 0.0,
        "stages": stages,
        "Q1_mean": float(np.mean([s["pregrasp"]["Q1"] for s in done])) if done else None,
        **{f"{k}_mean": (float(np.mean([s["pregrasp"][k] for s in done]))
                         if done and all(k in s["pregrasp"] for s in done) else None)
           for k in ("Q1_paper", "Q1_ddg")},
        "PN_mm_mean": float(np.mean([s["pregrasp"]["PN_mm"] for s in done])) if done else None,
        "div_deg": float(DiversityDeg(np.array(q))) if len(q) > 1 else None,
        "max_object_displacement_mm_mean": float(np.mean(
            [t["max_object_displacement_mm"] for s in done for t in s["trials"]]))
        if done else None,
        "seconds_per_scene_mean": float(np.mean([s["timings_s"].get("total", 0.0)
                                                 for s in scenes])),
    }


def SceneRecordPath(task: SceneTask, records_dir: Path) -> Path:
    """The file of one scene's result, keyed by everything that changes it (module docstring)."""
    config = asdict(task.config)
    for independent in ("settings", "num_scenes", "first_scene", "workers", "pregrasp_cache"):
        config.pop(independent)
    key = json.dumps([task.setting, task.index, task.objects, task.scene_seed, config],
                     sort_keys=True)
    digest = hashlib.sha1(key.encode()).hexdigest()[:12]
    return Path(records_dir) / f"{task.setting}_{task.index:03d}_{digest}.json"


def EvaluateEndToEnd(config: EndToEndConfig, progress=print, *,
                     executor: Executor | None = None,
                     records_dir: Path | None = None) -> dict:
    """Runs every scene of every setting; returns the report (see the module docstring).

    The scenes run on ``executor`` (e.g. Ray tasks; left open) if given, else on
    ``config.workers`` local processes; the results come back here, in order.

    Args:
        config: what to evaluate.
        progress: called with one line per scene.
        executor: where the scenes run (None: ``config.workers`` local processes).
        records_dir: per-scene result files: written as scenes finish, read back by a rerun
            (None: none; the evaluation starts over).
    """
    started = RunProvenance()
    tasks = MakeSceneTasks(config)
    paths = [None] * len(tasks)
    if records_dir is not None:
        Path(records_dir).mkdir(parents=True, exist_ok=True)
        paths = [SceneRecordPath(t, records_dir) for t in tasks]
    results = [json.loads(path.read_text()) for path in paths if path and path.exists()]
    todo = [(t, path) for t, path in zip(tasks, paths) if not (path and path.exists())]
    if results:
        progress(f"{len(results)} of {len(tasks)} scenes read from {records_dir}; running "
                 f"{len(todo)}")

    def Done(path: Path | None, result: dict) -> None:
        if path is not None:
            # Which code made it: a resumed evaluation may span commits.
            result["provenance"] = {k: started[k] for k in ("commit", "dirty", "date")}
            AtomicWrite(path, json.dumps(result, indent=1))
        results.append(result)
        wins = sum(t["success"] for t in result["trials"])
        note = (f"{wins}/{config.trials} lifted" if result["stage"] == "done"
                else f"failed at {result['stage']}: {result['error'].splitlines()[0][:100]}")
        progress(f"[{len(results)}/{len(tasks)}] {result['setting']} scene {result['index']} "
                 f"({'+'.join(result['objects'])}): {note} "
                 f"({result['timings_s'].get('total', 0.0):.0f} s)")

    start = time.perf_counter()
    with GivenOrLocal(executor, workers=config.workers) as runner:
        for (_, path), result in zip(todo, runner.Map(_RunSceneInWorker,
                                                      [t for t, _ in todo])):
            Done(path, result)
    results.sort(key=lambda r: (SETTINGS.index(r["setting"]), r["index"]))
    return Stamped({
        "config": asdict(config),
        "settings": {s: SummarizeSetting([r for r in results if r["setting"] == s],
                                         config.trials) for s in config.settings},
        "seconds": time.perf_counter() - start,
        "scenes": results,
    }, started=started, checkpoints=[config.pipeline.proposal.diffusion_checkpoint,
                                     config.pipeline.lift.policy_checkpoint])


def WriteEndToEndReport(out_dir: Path, report: dict) -> Path:
    """Writes ``end_to_end.json``, ``end_to_end.md`` (a Table II style table) and a bar chart."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "end_to_end.json"
    path.write_text(json.dumps(report, indent=1))
    config = report["config"]
    # The paper's rates are for pairs (Table II); Sec. IV-E gives none for more objects.
    objects = config.get("num_objects", 2)
    rows = ["| setting | success (%) | of reached (%) | scenes x trials | pipeline failures | "
            "Q1 | Q1 (paper's convention) | Q1 (Liu et al.) | PN [mm] | Div [deg] | "
            "paper success (%) |",
            "|" + "---|" * 11]

    def Fmt(x, spec):
        return "—" if x is None else format(x, spec)

    for setting, s in report["settings"].items():
        failures = ", ".join(f"{k} {v}" for k, v in s["stages"].items() if k != "done") or "0"
        rows.append(f"| {setting} | {100 * s['success_rate']:.1f} | "
                    f"{100 * s['success_rate_of_reached']:.1f} | {s['scenes']} x "
                    f"{config['trials']} | {failures} | {Fmt(s['Q1_mean'], '.3f')} | "
                    f"{Fmt(s.get('Q1_paper_mean'), '.3f')} | "
                    f"{Fmt(s.get('Q1_ddg_mean'), '.3f')} | "
                    f"{Fmt(s['PN_mm_mean'], '.2f')} | {Fmt(s['div_deg'], '.1f')} | "
                    f"{PAPER_SUCCESS.get(setting, '—') if objects == 2 else '—'} |")
    (out_dir / "end_to_end.md").write_text(
        f"End-to-end (reach + lift, UR10e arm), {objects} objects per scene, controller "
        f"{_Controller(config)}, seed {config['seed']}, {report['seconds'] / 60:.1f} min\n\n"
        + "\n".join(rows) + "\n")
    import matplotlib  # deferred: plotting only when a report is written
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(1.2 * len(report["settings"]) + 2, 3))
    names = list(report["settings"])
    ax.bar(names, [100 * report["settings"][n]["success_rate"] for n in names])
    ax.set_ylabel("end-to-end success [%]")
    ax.set_ylim(0, 100)
    ax.set_title(f"reach + lift, {_Controller(config)}")
    fig.tight_layout()
    fig.savefig(out_dir / "end_to_end.png", dpi=100)
    plt.close(fig)
    return path


def _Controller(config: dict) -> str:
    """The lifting controller named by a report's config."""
    return config["pipeline"]["lift"]["controller"]
