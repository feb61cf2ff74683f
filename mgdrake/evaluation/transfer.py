"""Floating hand versus arm on the same pre-grasps: the transfer benchmark's scenes and runs.

The same pre-grasp is executed (a) on the floating hand placed at it (the lifting protocol)
and (b) as the UR10e's planned reach followed by the lift (``BuildLiftEpisode`` with a
reach prefix), each on the same trial perturbations, and each execution's per-phase funnel
(``systems.episode_funnel``) is recorded. ``benchmarks/bench_transfer.py`` runs it.
"""

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mgdrake.diffusion.splits import SettingCombinations
from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.lifting.perturbation import Perturbation, SamplePerturbation
from mgdrake.pipeline.acquire import AcquisitionConfig
from mgdrake.pipeline.run import (
    CachedProposer,
    LoadPipelineScenario,
    MakePipelineScene,
    RunPipeline,
    ScenarioForScene,
    ScenarioProposer,
)
from mgdrake.pipeline.simulate import SimulateReachAndLift
from mgdrake.robot import HAND_INSTANCE, FingerJointNames
from mgdrake.torch_threads import UseTorchThreads
from systems.episode_funnel import PhaseFunnel, PhaseTimes, RecordEpisode
from systems.lift_episode import BuildLiftEpisode, ReachPrefix

# The arm's executions: the reach and the lift in one go ("arm"); a closing leg on the plan
# after the reach ("arm_close"); closed-loop acquisition: look again, re-plan, close
# ("arm_acquire"), or look at the approach pose and play the rest of the reach onto the
# corrected pre-grasp ("arm_look_first"; mgdrake.pipeline.acquire).
VARIANT_MODES = {"arm": "off", "arm_close": "close", "arm_acquire": "look_again",
                 "arm_look_first": "look_first"}  # each variant's acquisition mode
# Bisections, not pipelines: the arm started at its IK solution for the pre-grasp with the
# grasp's fingers and no reach, so the lift is measured without what the reach leaves; then
# with one part of the reach's end state put back: its fingers (the lift closing them onto
# the grasp's, as after the reach) or its objects (where the approach and settle left them).
AT_PREGRASP_VARIANTS = {"arm_at_pregrasp": (), "arm_at_pregrasp_arrival": ("fingers",),
                        "arm_at_pregrasp_pushed": ("objects",)}
# The other way round: the floating hand at the pre-grasp's palm pose with the fingers where
# the reach plans them to arrive (off their contacts, clear of the planned objects), so that
# it closes from where a reaching hand must ("floating_arrival"), not from its contacts.
FLOATING_VARIANTS = ("floating_arrival",)
ARM_VARIANTS = (*VARIANT_MODES, *AT_PREGRASP_VARIANTS, *FLOATING_VARIANTS)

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
        variants: the arm executions compared with the floating hand (``ARM_VARIANTS``).
    """

    index: int
    objects: list[str]
    scene_seed: int
    trials: int
    seed: int
    cache_dir: str
    scenario_name: str = "FirstReachable"
    scenario_text: str = ""
    variants: list[str] = field(default_factory=lambda: ["arm"])


def TransferTasks(*, num_scenes: int, trials: int, seed: int, cache_dir: str,
                  tuning: bool = False, scenario_text: str = "",
                  variants: list[str] = ("arm",)) -> list[TransferTask]:
    """Scenes of training pairs on seeds of their own (``tuning`` picks the tuning set)."""
    offset = TUNING_SEED_OFFSET if tuning else EVALUATION_SEED_OFFSET
    pairs = SettingCombinations("Gen-Pl")
    rng = np.random.default_rng([seed, offset])
    return [TransferTask(index=i, objects=list(pairs[int(rng.integers(len(pairs)))]),
                         scene_seed=offset + i, trials=trials, seed=seed,
                         cache_dir=cache_dir, scenario_text=scenario_text,
                         variants=list(variants))
            for i in range(num_scenes)]


def SceneKey(task: TransferTask) -> str:
    """The scene's file name stem: its index, seed and objects (another ``--seed`` draws
    other objects for the same scene seed, so the objects are part of the key)."""
    return f"scene_{task.index:03d}_{task.scene_seed}_{'+'.join(task.objects)}"


def TransferScene(task: TransferTask, *, progress) -> tuple:
    """(the pipeline scenario, the placed scene, its cached proposer) of one scene: the
    proposals are saved under ``task.cache_dir`` and reused by a later run."""
    scenario = ScenarioForScene(
        LoadPipelineScenario(task.scenario_name, text=task.scenario_text),
        objects=task.objects, seed=task.scene_seed)
    scene = MakePipelineScene(scenario.scene, seed=scenario.seed, warn=progress)
    cache = Path(task.cache_dir) / SceneKey(task)
    propose = CachedProposer(ScenarioProposer(scenario, scene, progress=progress),
                             scene=scene,
                             cache=lambda round_: cache.with_name(f"{cache.name}_r{round_}.yaml"),
                             progress=progress)
    return scenario, scene, propose


def TrialPerturbations(task: TransferTask, scenario) -> list:
    """None (the unperturbed trial), then ``task.trials`` draws of the lifting protocol."""
    return [None] + [
        SamplePerturbation(scenario.perturbation, len(task.objects),
                           seed=[task.seed, task.scene_seed, k]) for k in range(task.trials)]


def RunTransferScene(task: TransferTask, progress=None) -> dict:
    """Proposes and plans the first reachable pre-grasp, then executes it on the floating
    hand and on the arm, unperturbed and in ``task.trials`` perturbed trials.

    Returns:
        {"index", "objects", "scene_seed", "stage", "error", "pregrasp", "reach_s",
        "trials": [{"perturbed", "floating": Funnel, "arm": Funnel}], "seconds"}.
    """
    UseTorchThreads()
    start = time.perf_counter()
    quiet = progress or (lambda line: None)
    scenario, scene, propose = TransferScene(task, progress=quiet)
    out = {"index": task.index, "objects": task.objects, "scene_seed": task.scene_seed,
           "stage": "scene", "error": "", "trials": []}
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
    # The arm's lift is the pipeline's: its height, and where it reads the object poses.
    arm = scenario.lift.ControllerConfig()
    for perturbation in TrialPerturbations(task, scenario):
        trial = {"perturbed": perturbation is not None,
                 "floating": FloatingTrial(pregrasp, controller=floating,
                                           perturbation=perturbation)}
        for variant in task.variants:
            trial[variant] = (
                FloatingTrial(pregrasp, controller=floating, perturbation=perturbation,
                              finger_positions=PlannedArrivalFingers(reach))
                if variant in FLOATING_VARIANTS else
                ArmTrial(variant, reach, controller=arm, perturbation=perturbation,
                         acquisition=scenario.acquisition))
        out["trials"].append(trial)
        quiet(f"scene {task.index}: " + ", ".join(
            f"{k} {trial[k]['success']}" for k in ("floating", *task.variants)))
    out["seconds"] = time.perf_counter() - start
    return out


def FloatingTrial(pregrasp, *, controller: LiftControllerConfig,
                  perturbation: Perturbation | None,
                  finger_positions: dict[str, float] | None = None) -> dict:
    """The floating hand's funnel at the pre-grasp (the lifting protocol), or, with
    ``finger_positions`` (finger joint name: angle), with those fingers put into the plant's
    start: the controller, built on the pre-grasp, still closes onto the grasp's own."""
    episode = BuildLiftEpisode(pregrasp=pregrasp, hand="floating", controller=controller,
                               perturbation=perturbation)
    if finger_positions is not None:
        SetFingerJoints(episode, finger_positions)
    return dataclasses.asdict(PhaseFunnel(RecordEpisode(episode), pregrasp, PhaseTimes(
        approach_end_s=0.0, lift_start_s=0.0, squeeze_s=controller.squeeze_s,
        lift_s=controller.lift_s, end_s=episode.end_s)))


def PlannedArrivalFingers(reach) -> dict[str, float]:
    """The finger joints at the planned reach's end (where it brings them, off their
    contacts), by name."""
    q_end = reach.timed.Position(reach.timed.duration)
    hand = reach.planning.GetModelInstanceByName(HAND_INSTANCE)
    return {name: float(q_end[reach.planning.GetJointByName(name, hand).position_start()])
            for name in FingerJointNames()}


def SetFingerJoints(episode, finger_positions: dict[str, float]) -> None:
    """Puts finger joint angles (by name) into an episode's plant start."""
    plant = episode.plant
    context = plant.GetMyMutableContextFromRoot(episode.context)
    hand = plant.GetModelInstanceByName(HAND_INSTANCE)
    for name, angle in finger_positions.items():
        plant.GetJointByName(name, hand).set_angle(context, angle)


def ArmTrial(variant: str, reach, *, controller, perturbation,
             acquisition: AcquisitionConfig | None = None) -> dict:
    """One arm execution (``ARM_VARIANTS``) of the reach's pre-grasp, simulated as the
    pipeline does (``SimulateReachAndLift``): its funnel, and for the acquisition variants
    what the acquisition did (``acquisition``'s settings, e.g. the scenario's, with the
    variant's mode)."""
    if variant not in ARM_VARIANTS or variant in FLOATING_VARIANTS:
        raise ValueError(f"unknown arm variant '{variant}': use "
                         f"{', '.join(v for v in ARM_VARIANTS if v not in FLOATING_VARIANTS)}")
    if variant in AT_PREGRASP_VARIANTS:
        return ArmAtPreGraspTrial(reach, controller=controller, perturbation=perturbation,
                                  from_reach=AT_PREGRASP_VARIANTS[variant])
    config = dataclasses.replace(acquisition or AcquisitionConfig(), mode=VARIANT_MODES[variant])
    # Cameras where something looks: the acquisition, or a controller on estimated poses.
    outcome = SimulateReachAndLift(reach, controller=controller,
                                   cameras=config.looks_again or controller.needs_cameras,
                                   perturbation=perturbation, acquisition=config)
    out = dataclasses.asdict(outcome.funnel)
    if outcome.acquisition is not None:
        out["acquisition"] = dataclasses.asdict(outcome.acquisition)
    return out


def ReachEndPositions(reach, *, controller: LiftControllerConfig,
                      perturbation: Perturbation | None) -> np.ndarray:
    """The arm station's positions where the reach hands over to the lift: the reach and its
    settle simulated as the ``arm`` variant's (``ReachPrefix``'s settle), without cameras."""
    episode = BuildLiftEpisode(pregrasp=reach.pregrasp, hand="arm", controller=controller,
                               perturbation=perturbation,
                               reach=ReachPrefix(planning=reach.planning, timed=reach.timed))
    RecordEpisode(episode, until_s=episode.start_s)
    return episode.plant.GetPositions(episode.plant.GetMyContextFromRoot(episode.context))


def ArmAtPreGraspTrial(reach, *, controller: LiftControllerConfig,
                       perturbation: Perturbation | None,
                       from_reach: tuple[str, ...] = ()) -> dict:
    """An ``AT_PREGRASP_VARIANTS`` funnel: the arm's lift from the reach's pre-grasp itself
    (``ArmAtPreGraspPositions``), with ``from_reach``'s parts of the reach's end state
    (``ReachEndPositions``) put in the plant's start: "fingers" (the controller still
    closes onto the grasp's own) and "objects".

    Raises:
        ValueError: a controller on estimated poses (these variants have no cameras), or an
            unknown part.
    """
    if controller.needs_cameras:
        raise ValueError("the arm-at-pre-grasp variants lift on the plant's object poses; "
                         "its controller reads estimated ones")
    unknown = set(from_reach) - {"fingers", "objects"}
    if unknown:
        raise ValueError(f"unknown parts of the reach's end state: {sorted(unknown)}; use "
                         f"'fingers' or 'objects'")
    pregrasp = reach.pregrasp
    episode = BuildLiftEpisode(pregrasp=pregrasp, hand="arm", controller=controller,
                               perturbation=perturbation)
    if from_reach:
        # The plant only: the controller was built on the pre-grasp's start, as after a reach.
        plant = episode.plant
        context = plant.GetMyMutableContextFromRoot(episode.context)
        ended = plant.CreateDefaultContext()
        plant.SetPositions(ended, ReachEndPositions(reach, controller=controller,
                                                    perturbation=perturbation))
        if "fingers" in from_reach:
            hand = plant.GetModelInstanceByName(HAND_INSTANCE)
            SetFingerJoints(episode, {name: plant.GetJointByName(name, hand).get_angle(ended)
                                      for name in FingerJointNames()})
        for name in (pregrasp.scene.InstanceNames() if "objects" in from_reach else ()):
            instance = plant.GetModelInstanceByName(name)
            plant.SetPositions(context, instance, plant.GetPositions(ended, instance))
    return dataclasses.asdict(PhaseFunnel(RecordEpisode(episode), pregrasp, PhaseTimes(
        approach_end_s=episode.start_s, lift_start_s=episode.start_s,
        squeeze_s=controller.squeeze_s, lift_s=episode.controller.lift_s,
        end_s=episode.end_s)))
