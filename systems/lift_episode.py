"""One lift episode: a pre-grasp, a controller and a perturbation in, heights and success out.

``RunLiftEpisode(task) -> EpisodeResult`` is a pure function of picklable dataclasses, so a
process pool (or Ray, later) can run episodes anywhere. It builds the lifting station for
the pre-grasp's (perturbed) scene with the hand at its palm pose and joints, connects a
``LiftController``, writes the perturbed friction and mass into the context, simulates the
controller's squeeze-lift-hold timeline and reads the success monitor.

The floating hand is the paper's protocol (the hand is placed at the pre-grasp; no reach).
The arm variant first solves the UR10e's IK for the palm pose (``mgdrake.planning.ik``) in the
planned scene and starts the arm there (``ArmAtPreGraspPositions``).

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

An open-loop replay of an exported trajectory (``mgdrake.pipeline.replay``) builds its
episode here too, with a ``systems.command_player.CommandPlayer`` in the lifter's place
(``player``); ``command_log_period_s`` logs the lifter's commands for the export.

PPO rollouts (``mgdrake.learning.rollout``) build their episodes here too, passing the
network in memory (``BuildEpisode(task, policy=..., policy_seed=..., step_hook=...)``)
instead of a checkpoint directory, so a residual policy is trained on exactly the wiring it
is evaluated with.
"""

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from pydrake.all import (
    Context,
    Diagram,
    DiagramBuilder,
    LeafSystem,
    LogVectorOutput,
    Meshcat,
    MultibodyPlant,
    RollPitchYaw,
    Simulator,
    VectorLogSink,
)

from mgdrake.errors import MgdrakeError
from mgdrake.grasp.pregrasp import PreGrasp
from mgdrake.lifting.base_lift import ArmLiftDuration
from mgdrake.lifting.controller_config import POLICY, LiftControllerConfig
from mgdrake.lifting.perturbation import ApplyPerturbation, Perturbation, PerturbScene
from mgdrake.lifting.policy import LoadPolicyCheckpoint, PolicyCheckpointError
from mgdrake.planning.driver_joints import LoadDriverJointsConfig
from mgdrake.planning.execute import AddReachCommands, StationPositions
from mgdrake.planning.timing import TimedPath
from mgdrake.robot import ARM_INSTANCE, HAND_INSTANCE, PALM_LINK, FingerJointNames
from mgdrake.station import MakeStation, Scenario
from systems.lift_controller import LiftController
from systems.lift_policy import AddLiftPolicy
from systems.lifting_station import (
    LiftingStationConfig,
    LiftingStationPlant,
    LoadLiftingStationConfig,
    MakeLiftingStation,
)
from systems.object_pose_estimator import (
    AddObjectPoseEstimator,
    ObjectPoseEstimator,
    ObjectPoseEstimatorConfig,
)
from systems.phase_switch import PhaseSwitch

# The station's command inputs; a variant has the hand's and either the base's or the arm's.
DESIRED_STATE_PORTS = ("hand.desired_state", "base.desired_state", "arm.desired_state")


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


def EpisodeScenario(pregrasp: PreGrasp, perturbation: Perturbation | None = None, *,
                    hand: str) -> Scenario:
    """The station scenario of an episode: the moved scene, the hand at the pre-grasp.

    Args:
        pregrasp: the pre-grasp (its scene, palm pose and finger joints).
        perturbation: moves the objects from where the pre-grasp was planned (None: not).
        hand: "floating" or "arm" (the arm variant ignores the palm pose: its start comes
            from IK or from a reach).
    """
    X_WH = pregrasp.X_WH
    scene = pregrasp.scene if perturbation is None else PerturbScene(pregrasp.scene,
                                                                     perturbation)
    return Scenario(hand=hand, scene=scene,
                    palm_translation=X_WH.translation().tolist(),
                    palm_rpy_deg=np.degrees(RollPitchYaw(X_WH.rotation()).vector()).tolist(),
                    finger_positions=pregrasp.finger_positions.tolist())


@dataclass
class ReachPrefix:
    """A played UR10e reach that comes before the lift in the same simulation.

    Attributes:
        planning: the planning plant the path was planned with (joint names are matched).
        timed: the jerk-limited timed joint path (``mgdrake.planning.timing``).
        settle_s: time between the end of the reach and the lift's start [s].
        start_s: the simulation time at which the path starts (a second leg continues an
            earlier simulation) [s].
        sample_times_s: the times (from the path's start) at which the reach source samples
            the path (a replay plays a file's own points); None: every 10 ms
            (``mgdrake.planning.execute.PlaybackTimes``).
    """

    planning: MultibodyPlant
    timed: TimedPath
    settle_s: float = 0.3
    start_s: float = 0.0
    sample_times_s: np.ndarray | None = None

    @property
    def end_s(self) -> float:
        """When the lift takes over [s]."""
        return self.start_s + self.timed.duration + self.settle_s


@dataclass
class LiftEpisode:
    """A built episode, ready to simulate.

    Attributes:
        diagram: the whole Diagram (the lifting station is its subsystem "lifting_station").
        context: the diagram's context, at the start state (perturbation applied).
        station: the lifting station.
        plant: the station's plant.
        lifter: the system that lifts (a ``LiftController`` or a ``LiftPolicySystem``).
        object_bodies: the objects' bodies, in scene order.
        start_s: when the lift starts (0, or the end of the reach and its settle) [s].
        end_s: when the episode ends: ``start_s`` plus the controller's timeline (or the
            policy's own episode length) [s].
        heights_logger: the ``lift_heights`` logger (with ``log_period_s``), or None.
        pose_estimator: the ``ObjectPoseEstimator`` on the station's cameras, or None.
        pregrasp: the pre-grasp the lifter starts from.
        command_loggers: the lifter's commands as it issued them (``hand.desired_state``
            and ``arm.desired_state`` or ``base.desired_state``, logged every
            ``command_log_period_s`` from the start), by port name; empty without a period.
        reach: the reach prefix the episode plays before the lift, or None.
        controller: the controller settings the lifter runs on (its lift stretched where
            the arm's limits ask: ``ArmLiftWithinLimits``), or None for a player.
    """

    diagram: Diagram
    context: Context
    station: Diagram
    plant: MultibodyPlant
    lifter: LeafSystem
    object_bodies: list
    start_s: float
    end_s: float
    heights_logger: VectorLogSink | None = None
    pose_estimator: ObjectPoseEstimator | None = None
    pregrasp: PreGrasp | None = None
    command_loggers: dict[str, VectorLogSink] = field(default_factory=dict)
    reach: ReachPrefix | None = None
    controller: LiftControllerConfig | None = None


def ArmLiftWithinLimits(plant: MultibodyPlant, *, q_start: np.ndarray,
                        controller: LiftControllerConfig) -> LiftControllerConfig:
    """``controller`` with its lift (``lift_s``) stretched until the arm's commanded joint
    speeds and accelerations stay within the UR10e driver's limits that every exported
    trajectory is checked against (``mgdrake/planning/driver_joints.yaml``); unchanged where
    they already do.

    Args:
        plant: the arm-variant station plant.
        q_start: its positions where the lift starts (the commanded ones: the reach's end).
        controller: the model-based controller's settings.
    """
    limits = {j.model_joints[0]: j for j in LoadDriverJointsConfig().arm}
    arm = [limits[plant.get_joint_actuator(i).joint().name()]
           for i in plant.GetJointActuatorIndices(plant.GetModelInstanceByName(ARM_INSTANCE))]
    lift_s = ArmLiftDuration(plant, q_start, height=controller.lift_height_m,
                             duration=controller.lift_s,
                             max_velocity=[j.max_velocity for j in arm],
                             max_acceleration=[j.max_acceleration for j in arm],
                             period_s=1.0 / controller.rate_hz)
    return controller if lift_s == controller.lift_s else replace(controller, lift_s=lift_s)


def BuildLiftEpisode(*, pregrasp: PreGrasp, hand: str, controller: LiftControllerConfig,
                     perturbation: Perturbation | None = None,
                     station_config: LiftingStationConfig | None = None,
                     policy=None, policy_seed: int | None = None,
                     step_hook: Callable | None = None,
                     action_override: Callable | None = None,
                     reach: ReachPrefix | None = None, meshcat: Meshcat | None = None,
                     log_period_s: float | None = None,
                     pose_estimator: ObjectPoseEstimatorConfig | None = None,
                     tracker_estimator: ObjectPoseEstimatorConfig | None = None,
                     q_start: np.ndarray | None = None,
                     command_log_period_s: float | None = None,
                     player: LeafSystem | None = None) -> LiftEpisode:
    """Builds a lift episode: the one builder of every episode Diagram in the project.

    The lifting station holds the pre-grasp's scene (moved by ``perturbation``). Without a
    reach the hand starts at the pre-grasp: the floating hand at its palm pose, the arm at
    the UR10e's IK solution for it (``ArmAtPreGraspPositions``). With a reach, the arm and
    hand start at the path's first configuration and follow it (``PhaseSwitch`` on
    ``arm.desired_state`` and ``hand.desired_state``) until ``reach.end_s``; the lifter
    then starts from the reach's end with the pre-grasp's own fingers (the reach may stop
    short of them).

    Args:
        pregrasp: the pre-grasp.
        hand: "floating" (the paper's protocol) or "arm".
        controller: the model-based controller's settings (and the episode's timeline; on
            the arm its lift is stretched where the arm's limits ask,
            ``ArmLiftWithinLimits``: the episode's ``controller``); with a ``policy``, its
            reference's settings.
        perturbation: the trial's object moves, friction and mass (None: the planned scene).
        station_config: cameras, point cloud and success height (its ``station`` is replaced
            by the episode's scenario); default: no cameras.
        policy: a ``LiftPolicy`` that lifts instead of the controller.
        policy_seed, step_hook, action_override: ``LiftPolicySystem``'s (DAgger, PPO).
        reach: a reach to play first (arm only).
        meshcat: the station draws into it.
        log_period_s: log ``lift_heights`` at this period (None: no log).
        pose_estimator: add an ``ObjectPoseEstimator`` on the station's cameras, seeded by
            the pre-grasp's (planned) object poses; needs cameras. A controller with
            ``object_poses: estimated`` gets a tracker of its own ("object_pose_tracker",
            updating every ``pose_update_period_s`` over the squeeze).
        tracker_estimator: the controller's tracker's fit settings (its timing is the
            controller's); None: ``pose_estimator``'s, or the defaults.
        q_start: the plant's positions at the start (e.g. the state an earlier simulation
            ended in); None: the reach's first configuration, or the pre-grasp.
        command_log_period_s: log the lifter's commands at this period (its control
            period: each sample is then one command it issued); None: no log.
        player: a system that plays recorded commands instead of a controller (a
            ``systems.command_player.CommandPlayer``: the same command ports, its own
            ``duration_s`` from ``start_s``); ``controller`` then only sets the
            pose-estimator settings.

    Raises:
        EpisodeConfigError: a reach for the floating hand, or a student policy or a
            controller on estimated object poses in a station without cameras.
        MgdrakeError: the arm cannot reach the pre-grasp (``UnreachableError``).
    """
    if reach is not None and hand != "arm":
        raise EpisodeConfigError("a reach needs the arm (hand='arm')")
    config = copy.copy(station_config) if station_config is not None else LiftingStationConfig()
    config.station = EpisodeScenario(pregrasp, perturbation, hand=hand)
    if policy is not None and policy.config.sees_point_cloud and not config.cameras:
        raise EpisodeConfigError("the vision policy needs the cameras' point cloud: build "
                                 "the episode with cameras")
    if policy is None and player is None and controller.needs_cameras and not config.cameras:
        raise EpisodeConfigError("a controller on estimated object poses needs the cameras: "
                                 "build the episode with cameras (LoadLiftingStationConfig("
                                 "'WithCameras')), or use object_poses: privileged")
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("lifting_station",
                                     MakeLiftingStation(config, meshcat=meshcat))
    plant = LiftingStationPlant(station)
    q_default = plant.GetPositions(plant.CreateDefaultContext())
    if reach is not None:
        if q_start is None:
            q_start = StationPositions(reach.planning, plant, reach.timed.Position(0.0),
                                       q_default)
        q_lift = StationPositions(reach.planning, plant,
                                  reach.timed.Position(reach.timed.duration), q_start)
        hand_instance = plant.GetModelInstanceByName(HAND_INSTANCE)
        for name, value in zip(FingerJointNames(), pregrasp.finger_positions):
            q_lift[plant.GetJointByName(name, hand_instance).position_start()] = value
        start_s = reach.end_s
    else:
        if q_start is None:
            # An unperturbed episode's own station holds the planned scene.
            q_start = (ArmAtPreGraspPositions(
                pregrasp, plant, planned_station=station if perturbation is None else None)
                if hand == "arm" else q_default)
        q_lift = q_start
        start_s = controller.start_time_s
    if hand == "arm" and player is None and policy is None:
        controller = ArmLiftWithinLimits(plant, q_start=q_lift, controller=controller)
    duration = controller.duration_s
    if player is not None:
        lifter = builder.AddNamedSystem("player", player)
        duration = player.duration_s
    elif policy is not None:
        lifter = AddLiftPolicy(builder, station=station, policy=policy, pregrasp=pregrasp,
                               q_start=q_lift, hand_variant=hand, reference=controller,
                               start_time_s=start_s, seed=policy_seed, step_hook=step_hook,
                               action_override=action_override)
        duration = policy.config.episode_s or duration
    else:
        lifter = builder.AddNamedSystem("controller", LiftController(
            plant, pregrasp=pregrasp, config=replace(controller, start_time_s=start_s),
            q_start=q_lift, hand_variant=hand))
        builder.Connect(station.GetOutputPort("state"), lifter.GetInputPort("state"))
    commands = {name: lifter.GetOutputPort(name) for name in DESIRED_STATE_PORTS
                if station.HasInputPort(name)}
    command_loggers = {} if command_log_period_s is None else {
        name: LogVectorOutput(port, builder, publish_period=command_log_period_s)
        for name, port in commands.items()}
    if reach is not None:
        played = AddReachCommands(builder, station_plant=plant, planning=reach.planning,
                                  timed=reach.timed, start_time=reach.start_s,
                                  times=reach.sample_times_s)
        for name, source in played.items():
            switch = builder.AddNamedSystem(f"{name}.switch", PhaseSwitch(
                source.size(), switch_time=start_s))
            builder.Connect(source, switch.GetInputPort("before"))
            builder.Connect(commands[name], switch.GetInputPort("after"))
            commands[name] = switch.GetOutputPort("output")
    for name, source in commands.items():
        builder.Connect(source, station.GetInputPort(name))
    for name in ("lift_heights", "success", "point_cloud", "contact_results", "state"):
        if station.HasOutputPort(name):
            builder.ExportOutput(station.GetOutputPort(name), name)
    builder.ExportOutput(lifter.GetOutputPort("action"), "action")
    estimator = None
    if pose_estimator is not None:
        estimator = AddObjectPoseEstimator(builder, lifting_station=station, config=config,
                                           scene=pregrasp.scene,
                                           estimator_config=pose_estimator)
    if policy is None and player is None and controller.needs_cameras:
        # The controller's own tracker, seeded by the planned poses, carrying its estimates
        # with the palm: it estimates during the squeeze (and, if asked, the lift); the held
        # objects move with the palm between and after its updates.
        tracker = AddObjectPoseEstimator(
            builder, lifting_station=station, config=config, scene=pregrasp.scene,
            estimator_config=replace(
                tracker_estimator or pose_estimator or ObjectPoseEstimatorConfig(),
                update_period_s=controller.pose_update_period_s, start_time_s=start_s,
                stop_time_s=(None if controller.track_through_lift
                             else start_s + controller.squeeze_s)),
            carrier=plant.GetBodyByName(PALM_LINK, plant.GetModelInstanceByName(
                HAND_INSTANCE)).index(),
            name="object_pose_tracker")
        builder.Connect(tracker.GetOutputPort("object_poses"),
                        lifter.GetInputPort("object_poses"))
    logger = None
    if log_period_s is not None:
        logger = LogVectorOutput(station.GetOutputPort("lift_heights"), builder,
                                 publish_period=log_period_s)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    context.SetTime(reach.start_s if reach is not None else 0.0)
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), q_start)
    bodies = [plant.GetBodyByName(n) for n in config.station.scene.InstanceNames()]
    if perturbation is not None:
        ApplyPerturbation(plant, station.GetSubsystemByName("station").GetSubsystemByName(
            "scene_graph"), context, bodies, perturbation)
    return LiftEpisode(diagram=diagram, context=context, station=station, plant=plant,
                       lifter=lifter, object_bodies=bodies, start_s=start_s,
                       end_s=start_s + duration, heights_logger=logger,
                       pose_estimator=estimator, pregrasp=pregrasp,
                       command_loggers=command_loggers, reach=reach,
                       controller=None if player is not None else replace(
                           controller, start_time_s=start_s))


def BuildEpisode(task: EpisodeTask, *, meshcat: Meshcat | None = None,
                 station_config: LiftingStationConfig | None = None, policy=None,
                 policy_seed: int | None = None, step_hook: Callable | None = None
                 ) -> LiftEpisode:
    """``BuildLiftEpisode`` for an ``EpisodeTask`` (its ``policy`` controller loaded).

    Args:
        task: the episode.
        meshcat: optional visualisation.
        station_config: cameras and point cloud settings; default: ``WithCameras`` if
            ``task.cameras``, else none.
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
    if task.controller.controller == POLICY and policy is None:
        policy = LoadEpisodePolicy(task.policy_checkpoint, cameras=bool(config.cameras))
    elif task.controller.controller != POLICY:
        policy = None
    return BuildLiftEpisode(pregrasp=task.pregrasp, hand=task.hand, controller=task.controller,
                            perturbation=task.perturbation, station_config=config,
                            policy=policy, policy_seed=policy_seed, step_hook=step_hook,
                            meshcat=meshcat)


def LoadEpisodePolicy(checkpoint: str | None, *, cameras: bool):
    """The ``policy`` controller's ``LiftPolicy``, checked for the station it will run in.

    Args:
        checkpoint: the checkpoint directory (``EpisodeTask.policy_checkpoint``).
        cameras: whether the station renders (and so has a ``point_cloud`` output).

    Raises:
        EpisodeConfigError: no checkpoint, a missing or corrupt one (the
            ``PolicyCheckpointError`` is its cause), or a student policy without cameras.
    """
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


def ArmAtPreGraspPositions(pregrasp: PreGrasp, plant: MultibodyPlant, *,
                           planned_station: Diagram | None = None) -> np.ndarray:
    """An arm station plant's default positions (its objects where its scenario puts them)
    with the UR10e and hand at the pre-grasp: the arm's IK solution for the planned scene.

    The IK is solved where the pre-grasp was planned, not in the trial's moved scene: moved
    objects may leave the fingers no clearance for an IK of their own, and every trial of a
    pre-grasp then starts the arm at the same configuration.

    Args:
        pregrasp: the pre-grasp.
        plant: the episode's station plant.
        planned_station: the station diagram that holds ``plant``, where its scene is the
            planned one (an unperturbed episode's): the IK is solved there; None: a station
            of the planned scene is built for it.

    Raises:
        UnreachableError: the arm cannot reach the pre-grasp.
    """
    from mgdrake.planning.ik import SolveArmIk  # SNOPT only where the arm is used
    if planned_station is None:
        planned_station = MakeStation(EpisodeScenario(pregrasp, None, hand="arm"))
        planned_plant = planned_station.GetSubsystemByName("plant")
    else:
        planned_plant = plant
    solved = planned_plant.GetMyContextFromRoot(planned_station.CreateDefaultContext())
    planned_plant.SetPositions(solved, SolveArmIk(planned_plant, solved, pregrasp.X_WH,
                                                  pregrasp.finger_positions))
    start = plant.CreateDefaultContext()
    for name in (ARM_INSTANCE, HAND_INSTANCE):
        plant.SetPositions(start, plant.GetModelInstanceByName(name), planned_plant.GetPositions(
            solved, planned_plant.GetModelInstanceByName(name)))
    return plant.GetPositions(start)


def RunLiftEpisode(task: EpisodeTask) -> EpisodeResult:
    """Builds and simulates one episode; see the module docstring.

    An episode that cannot run (``MgdrakeError`` while building) is returned as a failure
    with its ``error``.

    Raises:
        EpisodeConfigError: the task itself is wrong (see ``BuildEpisode``).
    """
    start = time.perf_counter()
    try:
        episode = BuildEpisode(task)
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
    diagram, context = episode.diagram, episode.context
    Simulator(diagram, context).AdvanceTo(episode.end_s)
    seconds = time.perf_counter() - built
    heights = diagram.GetOutputPort("lift_heights").Eval(context)
    threshold = episode.station.GetSubsystemByName("success_monitor").threshold()
    return EpisodeResult(
        controller=task.label or task.controller.controller,
        pregrasp_index=task.pregrasp_index, trial=task.trial,
        success=bool(diagram.GetOutputPort("success").Eval(context)[0]),
        lift_heights_m=heights.tolist(), min_height_m=float(heights.min()),
        objects_lifted=int(np.sum(heights >= threshold)), seconds=seconds,
        build_seconds=built - start, friction=task.perturbation.friction,
        mass_scale=task.perturbation.mass_scale)
