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

``WriteEndToEndReport`` writes ``end_to_end.json``, ``end_to_end.md`` and ``end_to_end.png``.
"""

import hashlib
import json
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from mgdrake.errors import MgdrakeError
from mgdrake.lifting.perturbation import PerturbationConfig
from mgdrake.worker_pool import SpawnedPool

SETTINGS = ("Syn-Pl", "Syn-Com", "Syn-Geo", "Gen-Pl", "Gen-Com", "Gen-Geo")
SCENE_SEED_OFFSET = 100_000
# Table II of the paper (execution success, %; specialist / generalist where it gives two).
PAPER_SUCCESS = {"Syn-Pl": "68.34 / 44.13", "Syn-Com": "26.73", "Syn-Geo": "22.55",
                 "Gen-Pl": "40.20 / 30.24", "Gen-Com": "23.32", "Gen-Geo": "15.65"}


class EndToEndError(MgdrakeError, ValueError):
    """An end-to-end evaluation request is invalid."""


@dataclass
class EndToEndConfig:
    """What to evaluate.

    Attributes:
        settings: rows of ``SETTINGS``.
        num_scenes: scenes per setting.
        num_objects: objects per scene; other than 2 only for the placement rows (Syn-Pl,
            Gen-Pl), whose scenes then draw distinct training objects (paper Sec. IV-E).
        trials: perturbed reach-and-lift simulations per scene.
        seed: seed of the combinations, placements, samplers and perturbations.
        controller: lifting controller (``PIPELINE_CONTROLLERS``: the model-based family,
            "teacher" or "policy").
        policy_checkpoint: the learned controller's checkpoint ("": its default).
        arm_trials: reachable candidates tried unperturbed, reach and lift, before the
            trials (0: the first reachable one).
        proposal_rounds: with arm trials, proposal batches drawn at most until a candidate
            lifts every object in all its trials (``select.ProposeAndChoose``).
        finger_opening: how far open the fingers arrive at the end of the reach (fraction
            of the way from the pre-grasp's fingers to the open hand).
        robust_trials: with arm trials, perturbed trials of each candidate that lifts
            unperturbed, to rank candidates by robustness (seeds apart from the trials').
        pregrasp_cache: directory of saved proposals ("": none).
        lift_height_m: commanded palm rise [m] (the app's default).
        perturbation: the per-trial perturbation ranges.
        cameras: simulate the three RGB-D cameras (slower; needed by a vision policy).
        diffusion_checkpoint: the ``Gen-`` rows' checkpoint ("": the committed one).
        workers: parallel scene processes.
        batch_size: DFC chains.
        steps: DFC Langevin steps (None: the app's default for the object count).
        refine_steps: DFC refinement steps (None: the app's default).
    """

    settings: list[str] = field(default_factory=lambda: ["Syn-Pl"])
    num_scenes: int = 10
    num_objects: int = 2
    trials: int = 5
    seed: int = 0
    controller: str = "model_based"
    policy_checkpoint: str = ""
    arm_trials: int = 3
    proposal_rounds: int = 3
    robust_trials: int = 0
    finger_opening: float = 0.2
    pregrasp_cache: str = ""
    lift_height_m: float = 0.20
    perturbation: PerturbationConfig = field(default_factory=PerturbationConfig)
    cameras: bool = False
    diffusion_checkpoint: str = ""
    workers: int = 1
    batch_size: int = 64
    steps: int | None = None
    refine_steps: int | None = None

    def Validate(self) -> "EndToEndConfig":
        unknown = [s for s in self.settings if s not in SETTINGS]
        if unknown or not self.settings:
            raise EndToEndError(f"unknown setting(s) {unknown or self.settings}: use "
                                f"{', '.join(SETTINGS)}")
        from mgdrake.pipeline.lift_controllers import PIPELINE_CONTROLLERS
        if self.controller not in PIPELINE_CONTROLLERS:
            raise EndToEndError(f"unknown controller '{self.controller}': use "
                                f"{', '.join(PIPELINE_CONTROLLERS)}")
        if not 0.0 <= self.finger_opening <= 1.0:
            raise EndToEndError(f"finger_opening must be in [0, 1], got {self.finger_opening}")
        if not 1 <= self.num_objects <= 5:
            raise EndToEndError(f"num_objects must be 1 to 5, got {self.num_objects}")
        if self.num_objects != 2 and any(not s.endswith("-Pl") for s in self.settings):
            raise EndToEndError(f"{self.num_objects} objects per scene: only the placement "
                                f"rows (Syn-Pl, Gen-Pl) are defined for other than pairs")
        if self.num_scenes < 1 or self.trials < 1:
            raise EndToEndError(f"need at least one scene and one trial, got "
                                f"{self.num_scenes} scenes x {self.trials} trials")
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
    from mgdrake.diffusion.splits import SettingCombinations
    if num_objects != 2:  # placement rows only (Validate): distinct training objects
        from mgdrake.objects import ObjectNames
        return [str(n) for n in rng.choice(ObjectNames(split="train"), size=num_objects,
                                           replace=False)]
    combinations = SettingCombinations("Gen-" + setting.split("-")[1])
    return list(combinations[int(rng.integers(len(combinations)))])


def MakeSceneTasks(config: EndToEndConfig) -> list[SceneTask]:
    """The scenes of every setting, drawn reproducibly from ``config.seed``."""
    config.Validate()
    tasks = []
    for s, setting in enumerate(config.settings):
        rng = np.random.default_rng([config.seed, SETTINGS.index(setting)])
        for i in range(config.num_scenes):
            objects = _Combination(setting, rng, config.num_objects)
            tasks.append(SceneTask(setting=setting, index=i, objects=objects,
                                   scene_seed=SCENE_SEED_OFFSET + 1000 * s + i, config=config))
    return tasks


def _CachePath(task: SceneTask, sampler: str, round_: int = 0) -> Path:
    """The scene's proposal file, keyed by everything that changes the proposals."""
    config = task.config
    key = json.dumps([task.objects, task.scene_seed, sampler, config.batch_size, config.steps,
                      config.refine_steps, config.diffusion_checkpoint]
                     + ([round_] if round_ else []))
    digest = hashlib.sha1(key.encode()).hexdigest()[:12]
    return Path(config.pregrasp_cache) / f"{task.setting}_{task.index:03d}_{digest}.yaml"


def _Propose(task: SceneTask, scene, progress, round_: int = 0) -> tuple[list, dict]:
    """A round's proposals for the scene, from the cache when it has them (failures too)."""
    from mgdrake.grasp.pregrasp import LoadPreGrasps, SavePreGrasps
    from mgdrake.pipeline.propose import ArmProposalConfig, NoPreGraspError, ProposePreGrasps
    from mgdrake.pipeline.select import RoundSeed
    config = task.config
    sampler = "dfc" if task.setting.startswith("Syn") else "diffusion"
    cache = _CachePath(task, sampler, round_) if config.pregrasp_cache else None
    if cache is not None and cache.with_suffix(".json").exists():
        info = json.loads(cache.with_suffix(".json").read_text())
        if "error" in info:
            raise NoPreGraspError(info["error"])
        progress(f"proposals from {cache}")
        return LoadPreGrasps(cache), info
    proposal = ArmProposalConfig(
        len(task.objects), sampler=sampler, diffusion_checkpoint=config.diffusion_checkpoint,
        batch_size=config.batch_size, steps=config.steps, refine_steps=config.refine_steps)
    try:
        candidates, info = ProposePreGrasps(scene, config=proposal,
                                            seed=RoundSeed(task.scene_seed, round_),
                                            progress=progress)
    except NoPreGraspError as e:
        if cache is not None:
            cache.parent.mkdir(parents=True, exist_ok=True)
            cache.with_suffix(".json").write_text(json.dumps({"error": str(e)}))
        raise
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        SavePreGrasps(cache, candidates)
        cache.with_suffix(".json").write_text(json.dumps(info))  # written last: complete
    return candidates, info


def RunScene(task: SceneTask, progress=None) -> dict:
    """Proposes, reaches and lifts one scene ``task.config.trials`` times.

    Returns:
        {"setting", "index", "objects", "scene_seed", "stage" ("done", "scene", "propose"
        or "reach"), "error", "trials": [{"success", "object_heights_m",
        "max_object_displacement_mm"}], "pregrasp": {...metrics}, "timings_s"}.
    """
    from mgdrake.lifting.controller_config import LiftControllerConfig
    from mgdrake.lifting.perturbation import SamplePerturbation
    from mgdrake.pipeline.lift_controllers import ResolveLiftController
    from mgdrake.pipeline.reach import NoReachError, PlanFirstReachable
    from mgdrake.pipeline.select import REPORTED_METRICS, ProposalClock, ProposeAndChoose
    from mgdrake.pipeline.simulate import SimulateReachAndLift
    from mgdrake.scene import SampleTabletopScene
    from mgdrake.torch_threads import UseTorchThreads

    UseTorchThreads()
    config = task.config
    quiet = progress or (lambda line: None)
    out = {"setting": task.setting, "index": task.index, "objects": task.objects,
           "scene_seed": task.scene_seed, "stage": "scene", "error": "", "trials": [],
           "pregrasp": {}, "timings_s": {}}
    start = time.perf_counter()
    try:
        scene = SampleTabletopScene(task.objects, seed=task.scene_seed)
        lifter = ResolveLiftController(
            config.controller, num_objects=len(task.objects), cameras=config.cameras,
            checkpoint=config.policy_checkpoint or None, warn=quiet)
        out["controller"] = lifter.name
        controller = LiftControllerConfig(controller=lifter.controller,
                                          lift_height_m=config.lift_height_m)
        clock = ProposalClock(lambda round_: _Propose(task, scene, quiet, round_))
        out["stage"] = "propose"
        chosen = time.perf_counter()
        try:
            if config.arm_trials > 0:
                reach = ProposeAndChoose(clock, rounds=config.proposal_rounds,
                                         controller=controller, policy=lifter.policy,
                                         max_trials=config.arm_trials, seed=task.scene_seed,
                                         progress=quiet, robust_trials=config.robust_trials,
                                         perturbation=config.perturbation,
                                         finger_opening=config.finger_opening)
            else:
                reach = PlanFirstReachable(clock(0), seed=task.scene_seed, progress=quiet,
                                           finger_opening=config.finger_opening)
        finally:
            out["rounds"] = clock.rounds
            # Planning and arm trials: the selection's time less the proposals' own.
            out["timings_s"].update(sample=clock.sample_s, optimize=clock.optimize_s,
                                    plan=time.perf_counter() - chosen - clock.wall_s)
        out["stage"] = "done"
    except (MgdrakeError, ValueError) as e:
        if isinstance(e, NoReachError):
            out["stage"] = "reach"
        out["error"] = str(e)
        out["timings_s"]["total"] = time.perf_counter() - start
        return out
    out["pregrasp"] = {k: reach.pregrasp.metrics.get(k) for k in REPORTED_METRICS}
    out["pregrasp"]["finger_positions"] = [float(q) for q in reach.pregrasp.finger_positions]
    simulate = time.perf_counter()
    for k in range(config.trials):
        perturbation = SamplePerturbation(config.perturbation, len(task.objects),
                                          seed=[config.seed, task.scene_seed, k])
        outcome = SimulateReachAndLift(reach, controller=controller, cameras=config.cameras,
                                       perturbation=perturbation, policy=lifter.policy)
        out["trials"].append({"success": outcome.success,
                              "object_heights_m": outcome.object_heights_m,
                              "max_object_displacement_mm": outcome.max_object_displacement_mm})
    out["timings_s"]["simulate"] = time.perf_counter() - simulate
    out["timings_s"]["total"] = time.perf_counter() - start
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
    from mgdrake.grasp.metrics import DiversityDeg
    return {
        "scenes": len(scenes), "trials": len(scenes) * trials, "successes": int(successes),
        "success_rate": successes / max(1, len(scenes) * trials),
        "success_rate_of_reached": (successes / (len(done) * trials)) if done else 0.0,
        "stages": stages,
        "Q1_mean": float(np.mean([s["pregrasp"]["Q1"] for s in done])) if done else None,
        "Q1_paper_mean": (float(np.mean([s["pregrasp"]["Q1_paper"] for s in done]))
                          if done and all("Q1_paper" in s["pregrasp"] for s in done) else None),
        "PN_mm_mean": float(np.mean([s["pregrasp"]["PN_mm"] for s in done])) if done else None,
        "div_deg": float(DiversityDeg(np.array(q))) if len(q) > 1 else None,
        "max_object_displacement_mm_mean": float(np.mean(
            [t["max_object_displacement_mm"] for s in done for t in s["trials"]]))
        if done else None,
        "seconds_per_scene_mean": float(np.mean([s["timings_s"].get("total", 0.0)
                                                 for s in scenes])),
    }


def EvaluateEndToEnd(config: EndToEndConfig, progress=print) -> dict:
    """Runs every scene of every setting; returns the report (see the module docstring)."""
    tasks = MakeSceneTasks(config)
    results = []

    def Done(result: dict) -> None:
        results.append(result)
        wins = sum(t["success"] for t in result["trials"])
        note = (f"{wins}/{config.trials} lifted" if result["stage"] == "done"
                else f"failed at {result['stage']}: {result['error'].splitlines()[0][:100]}")
        progress(f"[{len(results)}/{len(tasks)}] {result['setting']} scene {result['index']} "
                 f"({'+'.join(result['objects'])}): {note} "
                 f"({result['timings_s'].get('total', 0.0):.0f} s)")

    start = time.perf_counter()
    if config.workers <= 1:
        for task in tasks:
            Done(_RunSceneInWorker(task))
    else:
        with SpawnedPool(max_workers=config.workers) as pool:
            for result in pool.map(_RunSceneInWorker, tasks):
                Done(result)
    results.sort(key=lambda r: (SETTINGS.index(r["setting"]), r["index"]))
    return {
        "config": asdict(config),
        "settings": {s: SummarizeSetting([r for r in results if r["setting"] == s],
                                         config.trials) for s in config.settings},
        "seconds": time.perf_counter() - start,
        "scenes": results,
    }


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
            "Q1 | Q1 (paper's convention) | PN [mm] | Div [deg] | paper success (%) |",
            "|" + "---|" * 10]

    def Fmt(x, spec):
        return "—" if x is None else format(x, spec)

    for setting, s in report["settings"].items():
        failures = ", ".join(f"{k} {v}" for k, v in s["stages"].items() if k != "done") or "0"
        rows.append(f"| {setting} | {100 * s['success_rate']:.1f} | "
                    f"{100 * s['success_rate_of_reached']:.1f} | {s['scenes']} x "
                    f"{config['trials']} | {failures} | {Fmt(s['Q1_mean'], '.3f')} | "
                    f"{Fmt(s.get('Q1_paper_mean'), '.3f')} | "
                    f"{Fmt(s['PN_mm_mean'], '.2f')} | {Fmt(s['div_deg'], '.1f')} | "
                    f"{PAPER_SUCCESS[setting] if objects == 2 else '—'} |")
    (out_dir / "end_to_end.md").write_text(
        f"End-to-end (reach + lift, UR10e arm), {objects} objects per scene, controller "
        f"{config['controller']}, seed {config['seed']}, {report['seconds'] / 60:.1f} min\n\n"
        + "\n".join(rows) + "\n")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(1.2 * len(report["settings"]) + 2, 3))
    names = list(report["settings"])
    ax.bar(names, [100 * report["settings"][n]["success_rate"] for n in names])
    ax.set_ylabel("end-to-end success [%]")
    ax.set_ylim(0, 100)
    ax.set_title(f"reach + lift, {config['controller']}")
    fig.tight_layout()
    fig.savefig(out_dir / "end_to_end.png", dpi=100)
    plt.close(fig)
    return path
