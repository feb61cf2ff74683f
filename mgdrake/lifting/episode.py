"""One lift episode: a pre-grasp, a controller and a perturbation in, heights and success out.

``RunLiftEpisode(task) -> EpisodeResult`` is a pure function of picklable dataclasses, so a
process pool (or Ray, later) can run episodes anywhere. It builds the lifting station for
the pre-grasp's (perturbed) scene with the hand at its palm pose and joints, connects a
``LiftController``, writes the perturbed friction and mass into the context, simulates the
controller's squeeze-lift-hold timeline and reads the success monitor.

The floating hand is the paper's protocol (the hand is placed at the pre-grasp; no reach).
The arm variant first solves the UR10e's IK for the palm pose (``mgdrake.planning.ik``) and
starts the arm there.

The ``policy`` controller runs the learned policy instead: ``LiftPolicySystem`` (named
"lift_policy") built from ``LoadPolicyCheckpoint(task.policy_checkpoint)`` and wired like the
``LiftController`` (``state`` and ``contact_results`` in, the hand and base/arm targets out;
a student policy also takes the station's ``point_cloud``, so its task needs ``cameras``).
Its episode lasts ``PolicyConfig.episode_s`` or, when that is None, the controller config's
``duration_s`` (squeeze + lift + hold), so the success monitor reads the same instant as for
the model-based controllers. A residual policy (``PolicyConfig.residual``) also gets the
model-based ``LiftController`` (named "controller", the task's controller config with
``controller="model_based"``) as its reference: the controller's commands feed the policy's
``reference.*`` inputs and the policy's corrected commands drive the station.

PPO rollouts (``mgdrake.lifting.rollout``) build their episodes here too, passing the
network in memory (``BuildEpisode(task, policy=..., policy_seed=..., step_hook=...)``)
instead of a checkpoint directory, so a residual policy is trained on exactly the wiring it
is evaluated with.
"""

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pydrake.all import DiagramBuilder, Meshcat, RollPitchYaw, Simulator

from mgdrake.errors import MgdrakeError
from mgdrake.grasp.pregrasp import PreGrasp
from mgdrake.lifting.controller_config import POLICY, LiftControllerConfig
from mgdrake.lifting.perturbation import ApplyPerturbation, Perturbation, PerturbScene
from mgdrake.station import Scenario
from systems.lift_controller import LiftController
from systems.lifting_station import (
    LiftingStationConfig,
    LiftingStationPlant,
    LoadLiftingStationConfig,
    MakeLiftingStation,
)


class EpisodeConfigError(MgdrakeError, ValueError):
    """An episode cannot be built as asked (e.g. a student policy without cameras).

    Unlike a per-episode failure (an unreachable arm pre-grasp), it is raised, not recorded.
    """


@dataclass
class EpisodeTask:
    """Everything one episode needs.

    Attributes:
        pregrasp: the pre-grasp (its scene, palm pose, joints and contacts).
        controller: the controller and its parameters.
        perturbation: this trial's object pose noise, friction and mass.
        hand: "floating" (the paper's protocol) or "arm".
        pregrasp_index: the pre-grasp's index in its set (bookkeeping).
        trial: the trial number (bookkeeping).
        policy_checkpoint: the ``policy`` controller's checkpoint directory (a string, so the
            task stays picklable); unused by the other controllers.
        cameras: build the station with ``systems/lifting_scenarios.yaml``'s ``WithCameras``
            (needed by a student policy's point cloud); False: no rendering.
        label: the name the result is reported under ("": ``controller.controller``; e.g.
            "teacher" for a ``policy`` episode run from the teacher's checkpoint).
    """

    pregrasp: PreGrasp
    controller: LiftControllerConfig
    perturbation: Perturbation
    hand: str = "floating"
    pregrasp_index: int = 0
    trial: int = 0
    policy_checkpoint: str | None = None
    cameras: bool = False
    label: str = ""


@dataclass
class EpisodeResult:
    """What happened.

    Attributes:
        controller: the controller's name.
        pregrasp_index: as in the task.
        trial: as in the task.
        success: every object rose at least the success height.
        lift_heights_m: each object's final height above its start [m].
        min_height_m: the lowest of them [m].
        objects_lifted: how many objects reached the success height.
        seconds: wall time of the simulation [s].
        build_seconds: wall time to build the diagram [s].
        friction: the objects' friction coefficients used (None: registry values).
        mass_scale: the objects' mass factors used.
        error: why the episode could not run (e.g. the arm cannot reach the pre-grasp), or
            None; such an episode counts as a failure.
    """

    controller: str
    pregrasp_index: int
    trial: int
    success: bool
    lift_heights_m: list[float]
    min_height_m: float
    objects_lifted: int
    seconds: float
    build_seconds: float
    friction: list[float] | None = None
    mass_scale: list[float] = field(default_factory=list)
    error: str | None = None


def EpisodeScenario(pregrasp: PreGrasp, perturbation: Perturbation, *, hand: str) -> Scenario:
    """The station scenario of an episode: the moved scene, the hand at the pre-grasp."""
    X_WH = pregrasp.X_WH
    return Scenario(hand=hand, scene=PerturbScene(pregrasp.scene, perturbation),
                    palm_translation=X_WH.translation().tolist(),
                    palm_rpy_deg=np.degrees(RollPitchYaw(X_WH.rotation()).vector()).tolist(),
                    finger_positions=pregrasp.finger_positions.tolist())


def BuildEpisode(task: EpisodeTask, *, meshcat: Meshcat | None = None,
                 station_config: LiftingStationConfig | None = None, policy=None,
                 policy_seed: int | None = None, step_hook: Callable | None = None):
    """(diagram, context, duration) of an episode, ready to simulate.

    Args:
        task: the episode.
        meshcat: optional visualisation.
        station_config: cameras and point cloud settings (its ``station`` is replaced by the
            episode's scenario); default: ``WithCameras`` if ``task.cameras``, else none.
        policy: the ``policy`` controller's ``LiftPolicy`` (PPO rollouts); None: loaded from
            ``task.policy_checkpoint``.
        policy_seed: ``LiftPolicySystem``'s ``seed`` (None: mean actions).
        step_hook: ``LiftPolicySystem``'s ``step_hook``.

    Raises:
        EpisodeConfigError: the ``policy`` controller without a (valid) checkpoint (the
            ``PolicyCheckpointError`` is its cause), or a student policy in a station without
            cameras.
        MgdrakeError: this episode cannot run (e.g. ``UnreachableError``, or a teacher built
            for another number of objects); ``RunLiftEpisode`` records it as a failure.
    """
    config = station_config or (LoadLiftingStationConfig("WithCameras") if task.cameras
                                else LiftingStationConfig())
    config.station = EpisodeScenario(task.pregrasp, task.perturbation, hand=task.hand)
    builder = DiagramBuilder()
    lifting = builder.AddNamedSystem("lifting_station",
                                     MakeLiftingStation(config, meshcat=meshcat))
    plant = LiftingStationPlant(lifting)
    q_start = plant.GetPositions(plant.CreateDefaultContext())
    if task.hand == "arm":
        q_start = _ArmStart(lifting, task.pregrasp)
    duration = task.controller.duration_s
    if task.controller.controller == POLICY:
        controller, duration = _AddPolicy(builder, lifting, task, q_start, policy=policy,
                                          seed=policy_seed, step_hook=step_hook)
    else:
        controller = _AddController(builder, lifting, task, task.controller, q_start)
        builder.Connect(lifting.GetOutputPort("state"), controller.GetInputPort("state"))
    for name in ("hand.desired_state", "base.desired_state", "arm.desired_state"):
        if lifting.HasInputPort(name):
            builder.Connect(controller.GetOutputPort(name), lifting.GetInputPort(name))
    builder.ExportOutput(lifting.GetOutputPort("lift_heights"), "lift_heights")
    builder.ExportOutput(lifting.GetOutputPort("success"), "success")
    builder.ExportOutput(controller.GetOutputPort("action"), "action")
    for name in ("point_cloud", "contact_results", "state"):
        if lifting.HasOutputPort(name):
            builder.ExportOutput(lifting.GetOutputPort(name), name)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), q_start)
    station = lifting.GetSubsystemByName("station")
    bodies = [plant.GetBodyByName(n) for n in config.station.scene.InstanceNames()]
    ApplyPerturbation(plant, station.GetSubsystemByName("scene_graph"), context, bodies,
                      task.perturbation)
    return diagram, context, duration


def LoadEpisodePolicy(checkpoint: str | None, *, cameras: bool):
    """The ``policy`` controller's ``LiftPolicy``, checked for the station it will run in.

    Args:
        checkpoint: the checkpoint directory (``EpisodeTask.policy_checkpoint``).
        cameras: whether the station renders (and so has a ``point_cloud`` output).

    Raises:
        EpisodeConfigError: no checkpoint, a missing or corrupt one (the
            ``PolicyCheckpointError`` is its cause), or a student policy without cameras.
    """
    # torch only where it is used
    from mgdrake.lifting.policy import LoadPolicyCheckpoint, PolicyCheckpointError
    if not checkpoint:
        raise EpisodeConfigError("the 'policy' controller needs a checkpoint directory "
                                 "(EpisodeTask.policy_checkpoint, --policy-checkpoint DIR)")
    try:
        policy = LoadPolicyCheckpoint(checkpoint)
    except PolicyCheckpointError as e:
        raise EpisodeConfigError(f"the 'policy' controller: {e}") from e
    if policy.config.sees_point_cloud and not cameras:
        raise EpisodeConfigError(f"the student policy in {checkpoint} needs the scene point "
                                 f"cloud: run with --cameras (EpisodeTask.cameras)")
    return policy


def _AddController(builder: DiagramBuilder, lifting, task: EpisodeTask,
                   config: LiftControllerConfig, q_start: np.ndarray) -> LiftController:
    return builder.AddNamedSystem("controller", LiftController(
        LiftingStationPlant(lifting), pregrasp=task.pregrasp, config=config, q_start=q_start,
        hand_variant=task.hand))


def _AddPolicy(builder: DiagramBuilder, lifting, task: EpisodeTask, q_start: np.ndarray, *,
               policy, seed: int | None, step_hook: Callable | None):
    """Adds "lift_policy" with its inputs connected; returns (system, duration)."""
    from systems.lift_policy import AddLiftPolicy
    if policy is None:
        policy = LoadEpisodePolicy(task.policy_checkpoint,
                                   cameras=lifting.HasOutputPort("point_cloud"))
    system = AddLiftPolicy(builder, station=lifting, policy=policy, pregrasp=task.pregrasp,
                           q_start=q_start, hand_variant=task.hand,
                           reference=task.controller, seed=seed, step_hook=step_hook)
    return system, policy.config.episode_s or task.controller.duration_s


def _ArmStart(lifting, pregrasp: PreGrasp) -> np.ndarray:
    from mgdrake.planning.ik import SolveArmIk  # SNOPT only where the arm is used
    plant = LiftingStationPlant(lifting)
    diagram_context = lifting.CreateDefaultContext()
    plant_context = plant.GetMyContextFromRoot(diagram_context)
    return SolveArmIk(plant, plant_context, pregrasp.X_WH, pregrasp.finger_positions)


def RunLiftEpisode(task: EpisodeTask) -> EpisodeResult:
    """Builds and simulates one episode; see the module docstring.

    An episode that cannot run (``MgdrakeError`` while building) is returned as a failure
    with its ``error``.

    Raises:
        EpisodeConfigError: the task itself is wrong (see ``BuildEpisode``).
    """
    start = time.perf_counter()
    try:
        diagram, context, duration = BuildEpisode(task)
    except EpisodeConfigError:
        raise
    except MgdrakeError as e:  # e.g. UnreachableError: the arm cannot reach the pre-grasp
        n = len(task.pregrasp.scene.objects)
        return EpisodeResult(
            controller=task.label or task.controller.controller,
            pregrasp_index=task.pregrasp_index, trial=task.trial, success=False,
            lift_heights_m=[0.0] * n, min_height_m=0.0, objects_lifted=0, seconds=0.0,
            build_seconds=time.perf_counter() - start,
            friction=task.perturbation.friction, mass_scale=task.perturbation.mass_scale,
            error=f"{type(e).__name__}: {e}")
    built = time.perf_counter()
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(duration)
    seconds = time.perf_counter() - built
    heights = diagram.GetOutputPort("lift_heights").Eval(context)
    threshold = diagram.GetSubsystemByName("lifting_station").GetSubsystemByName(
        "success_monitor").threshold()
    return EpisodeResult(
        controller=task.label or task.controller.controller,
        pregrasp_index=task.pregrasp_index, trial=task.trial,
        success=bool(diagram.GetOutputPort("success").Eval(context)[0]),
        lift_heights_m=heights.tolist(), min_height_m=float(heights.min()),
        objects_lifted=int(np.sum(heights >= threshold)), seconds=seconds,
        build_seconds=built - start, friction=task.perturbation.friction,
        mass_scale=task.perturbation.mass_scale)
