"""The lift evaluation: N pre-grasps x K perturbed trials per controller, in parallel processes.

``Evaluate(pregrasps, config)`` makes one ``EpisodeTask`` per (controller, pre-grasp, trial),
runs them with ``RunLiftEpisode`` in a process pool (spawned workers; one function call per
episode, so the same tasks can go to Ray unchanged), and summarises each controller.
Every controller sees the same perturbations: trial k of pre-grasp i draws its perturbation
from the seed (config.seed, i, k), so the comparison is paired. The ``policy`` controller
(the learned ``LiftPolicySystem`` from ``config.policy_checkpoint``: by default the vision
student, as in the pipeline, which needs ``config.cameras``) and the ``teacher`` controller
(``config.teacher_checkpoint``) run beside the others; their checkpoints are loaded and
checked once before any episode starts.

``WriteReport(out_dir, report)`` writes ``lift.json`` and the bar chart ``lift.png``. The
JSON's top level is the first controller's summary (``controller``, ``episodes``,
``success_rate``, ``mean_min_height_m``, ``seconds``, ...), ``side_by_side`` holds every
controller's summary, ``protocol`` the settings, and ``episodes_detail`` each episode.
"""

import json
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from mgdrake.errors import MgdrakeError
from mgdrake.executor import Executor, GivenOrLocal
from mgdrake.grasp.pregrasp import PreGrasp
from mgdrake.lifting.controller_config import (
    CONTROLLERS,
    LEARNED_CHECKPOINTS,
    POLICY,
    TEACHER,
    LiftControllerConfig,
)
from mgdrake.lifting.perturbation import PerturbationConfig, SamplePerturbation
from mgdrake.provenance import RunProvenance, Stamped
from mgdrake.torch_threads import UseTorchThreads
from systems.lift_episode import (
    EpisodeConfigError,
    EpisodeResult,
    EpisodeTask,
    LoadEpisodePolicy,
    RunLiftEpisode,
)

HAND_FRICTION = 1.0  # the hand model's collision geometry (shadow_hand_right.urdf)
TABLE_FRICTION = 0.5


class EvaluationError(MgdrakeError, ValueError):
    """An evaluation request is invalid (no pre-grasps, unknown controller, ...)."""


@dataclass
class EvaluationConfig:
    """What to evaluate and how.

    Attributes:
        controllers: controller names (``CONTROLLERS`` and ``POLICY``), run side by side on
            the same perturbations.
        trials: K, perturbed trials per pre-grasp.
        seed: seed of the perturbations.
        perturbation: the perturbation ranges.
        controller: parameters shared by the controllers (``controller`` is overridden).
        hand: "floating" (the paper's protocol) or "arm".
        workers: parallel processes (1: run in this process).
        policy_checkpoint: the ``policy`` controller's checkpoint directory (default: the
            vision student, ``checkpoints/lift_policy/student``, which needs ``cameras``).
        teacher_checkpoint: the ``teacher`` controller's checkpoint directory (a teacher
            policy; default: ``checkpoints/lift_policy/teacher_residual``), so a teacher and
            a student (``policy``) run side by side.
        cameras: render the station's cameras (``WithCameras``; a student policy needs them).
    """

    controllers: list[str] = field(default_factory=lambda: list(CONTROLLERS))
    trials: int = 5
    seed: int = 0
    perturbation: PerturbationConfig = field(default_factory=PerturbationConfig)
    controller: LiftControllerConfig = field(default_factory=LiftControllerConfig)
    hand: str = "floating"
    workers: int = 2
    policy_checkpoint: str = str(LEARNED_CHECKPOINTS[POLICY])
    teacher_checkpoint: str = str(LEARNED_CHECKPOINTS[TEACHER])
    cameras: bool = False


def MakeEpisodeTasks(pregrasps: list[PreGrasp], config: EvaluationConfig) -> list[EpisodeTask]:
    """One task per (controller, pre-grasp, trial); perturbations shared across controllers.

    Raises:
        EvaluationError: no pre-grasps, no trials, an unknown controller, or a ``policy``
            checkpoint that cannot run here (missing, corrupt, or a student without cameras).
    """
    if not pregrasps:
        raise EvaluationError("no pre-grasps to evaluate")
    if config.trials < 1:
        raise EvaluationError(f"trials must be at least 1, got {config.trials}")
    unknown = [c for c in config.controllers if c not in (*CONTROLLERS, POLICY, TEACHER)]
    if unknown or not config.controllers:
        raise EvaluationError(f"unknown controller(s) {unknown}: choose from "
                              f"{', '.join((*CONTROLLERS, POLICY, TEACHER))}")
    checkpoints = {}
    for name, directory in ((POLICY, config.policy_checkpoint),
                            (TEACHER, config.teacher_checkpoint)):
        if name not in config.controllers:
            continue
        checkpoints[name] = str(Path(directory).resolve())
        try:
            policy = LoadEpisodePolicy(checkpoints[name], cameras=config.cameras)
        except EpisodeConfigError as e:
            raise EvaluationError(str(e)) from e
        if name == TEACHER and policy.config.variant != "teacher":
            raise EvaluationError(f"the teacher controller's checkpoint {directory} holds a "
                                  f"'{policy.config.variant}' policy")
    tasks = []
    for name in config.controllers:
        runs = POLICY if name == TEACHER else name
        controller = replace(config.controller, controller=runs).Validate()
        for i, pregrasp in enumerate(pregrasps):
            for k in range(config.trials):
                seed = int(np.random.SeedSequence([config.seed, i, k]).generate_state(1)[0])
                perturbation = SamplePerturbation(config.perturbation,
                                                  len(pregrasp.scene.objects), seed=seed)
                tasks.append(EpisodeTask(pregrasp=pregrasp, controller=controller,
                                         perturbation=perturbation, hand=config.hand,
                                         pregrasp_index=i, trial=k,
                                         policy_checkpoint=checkpoints.get(name),
                                         cameras=config.cameras, label=name))
    return tasks


def RunEpisodes(tasks: list[EpisodeTask], *, workers: int,
                executor: Executor | None = None) -> list[EpisodeResult]:
    """Runs the episodes, in order: on ``executor`` (e.g. Ray tasks) if given, else in
    ``workers`` spawned processes (in this process for one)."""
    with GivenOrLocal(executor, workers=workers, initializer=UseTorchThreads) as runner:
        return list(runner.Map(RunLiftEpisode, tasks,
                               chunksize=max(1, len(tasks) // (8 * runner.workers))))


def Summarize(results: list[EpisodeResult], controller: str) -> dict:
    """The summary of one controller's episodes."""
    mine = [r for r in results if r.controller == controller]
    if not mine:
        return {"controller": controller, "episodes": 0}
    n = len(mine)
    return {
        "controller": controller,
        "episodes": n,
        "success_rate": sum(r.success for r in mine) / n,
        "mean_min_height_m": float(np.mean([r.min_height_m for r in mine])),
        "any_object_lifted_rate": sum(r.objects_lifted > 0 for r in mine) / n,
        "errors": sum(r.error is not None for r in mine),
        "seconds": float(sum(r.seconds + r.build_seconds for r in mine)),
        "sim_seconds_per_episode": float(np.mean([r.seconds for r in mine])),
        "build_seconds_per_episode": float(np.mean([r.build_seconds for r in mine])),
    }


def Evaluate(pregrasps: list[PreGrasp], config: EvaluationConfig, *,
             executor: Executor | None = None) -> dict:
    """Runs the evaluation; returns the report (see the module docstring for its layout).

    The episodes run on ``executor`` (e.g. Ray tasks; left open) if given, else on
    ``config.workers`` local processes; the report is the same either way."""
    started = RunProvenance()
    tasks = MakeEpisodeTasks(pregrasps, config)
    start = time.perf_counter()
    results = RunEpisodes(tasks, workers=config.workers, executor=executor)
    wall = time.perf_counter() - start
    summaries = [Summarize(results, name) for name in config.controllers]
    report = dict(summaries[0])
    report["wall_seconds"] = wall
    report["side_by_side"] = summaries
    report["protocol"] = {
        "pregrasps": len(pregrasps), "trials": config.trials, "seed": config.seed,
        "hand": config.hand, "perturbation": asdict(config.perturbation),
        "controller": asdict(config.controller), "workers": config.workers,
        "cameras": config.cameras,
        "policy_checkpoint": config.policy_checkpoint if POLICY in config.controllers else None,
        "teacher_checkpoint": (config.teacher_checkpoint if TEACHER in config.controllers
                               else None),
        "hand_friction": HAND_FRICTION, "table_friction": TABLE_FRICTION,
        "success": "every object >= 10 cm above its start at the end of the hold",
        "approach": "hand placed at the pre-grasp (no reach)",
    }
    report["episodes_detail"] = [asdict(r) for r in results]
    protocol = report["protocol"]
    return Stamped(report, started=started, checkpoints=[protocol["policy_checkpoint"],
                                                         protocol["teacher_checkpoint"]])


def WriteReport(out_dir: Path, report: dict) -> Path:
    """Writes ``lift.json`` and ``lift.png`` into out_dir; returns the JSON's path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "lift.json"
    path.write_text(json.dumps(report, indent=1))
    PlotSuccessRates(report["side_by_side"], out_dir / "lift.png",
                     title=_Title(report["protocol"]))
    return path


def _Title(protocol: dict) -> str:
    p = protocol["perturbation"]
    return (f"{protocol['pregrasps']} pre-grasps x {protocol['trials']} trials; pose noise "
            f"{p['position_noise_m'] * 1000:.0f} mm, friction {p['friction_range']}, "
            f"mass x{p['mass_scale_range']}")


def PlotSuccessRates(summaries: list[dict], path: Path, *, title: str = "") -> None:
    """Bar chart of each controller's success rate and any-object-lifted rate."""
    # deferred: matplotlib only when a report is written
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [s["controller"] for s in summaries]
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(6, 3.5))
    all_rates = [100 * s.get("success_rate", 0.0) for s in summaries]
    any_rates = [100 * s.get("any_object_lifted_rate", 0.0) for s in summaries]
    ax.bar(x - 0.2, all_rates, 0.4, label="all objects >= 10 cm")
    ax.bar(x + 0.2, any_rates, 0.4, label="at least one object")
    for xi, rate in zip(x, all_rates):
        ax.text(xi - 0.2, rate + 1, f"{rate:.0f}%", ha="center", fontsize=8)
    ax.set_xticks(x, names)
    ax.set_ylim(0, 105)
    ax.set_ylabel("success [%]")
    ax.set_title(title, fontsize=8)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
