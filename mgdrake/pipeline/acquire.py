"""Closed-loop grasp acquisition on the arm: look again, re-plan, then close.

The reach brings the palm to the planned pre-grasp with the fingers partly open, planned for
where the objects were when the scene was observed. Before the fingers close:

1. ``EstimateObjectPoses``: the station's cameras see the objects again
   (``systems.object_pose_estimator``); an object the cameras cannot see keeps its planned
   pose, with a warning.
2. ``CorrectPreGrasp``: the Drake pre-grasp program is solved again for the estimated poses,
   warm-started from the planned pre-grasp moved with its objects (a second or two).
3. ``PlanClosingLeg``: Newton steps on the palm's Jacobian move the arm from where it is to
   the corrected palm pose (a small correction: no collision search), and a straight
   joint-space path from where the arm and fingers are now to it, timed with jerk limits
   and a finger speed cap, closes every finger at once: the fingers reach their contacts
   together, not one after another.

Looking first (``look_first``) does the same at the reach's approach pose instead, 6 cm
back with the fingers open, before anything has come near the objects: the rest of the
reach is played onto the corrected pre-grasp (``mgdrake.pipeline.reach_tail``), so the
fingers come in on where the objects are, not where they were planned (objects moved a few
millimetres after planning were hit and pushed by the fingers on the way in,
``benchmarks/RESULTS.md``). With ``correct_above_m`` it corrects only where the rest of the
planned reach would come that much deeper into the estimated objects than planned
(``mgdrake.pipeline.tail_intrusion``), and plays the plan where the objects moved out of its
way; with ``correct_objects: intruding`` the grasp is corrected for the objects the reach
would meet alone, the others kept where they were planned, so that the palm moves less.

``mgdrake.pipeline.simulate.SimulateReachAndLift`` runs the approach, these steps and the
closing leg (or the rest of the reach) plus the lift (``AcquisitionConfig``).
"""

import dataclasses
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
from pydrake.all import (
    JacobianWrtVariable,
    MultibodyPlant,
    PiecewisePolynomial,
    RigidTransform,
)

from mgdrake.errors import MgdrakeError
from mgdrake.grasp.pregrasp import PreGrasp
from mgdrake.grasp.program import OptimizePreGrasp, ProgramConfig
from mgdrake.lifting.contacts import CachedHandModel, LinkFinger
from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.lifting.perturbation import Perturbation
from mgdrake.pipeline.arrival import CoupledLeastSquaresStep
from mgdrake.pipeline.reach_tail import (
    ApproachPoseTime,
    ArmConfigurationFor,
    ClearedArrivalChange,
    PlannedReachTail,
    ReachCorrection,
    ReplannedReachTail,
    ShiftedReachTail,
)
from mgdrake.pipeline.tail_intrusion import MovedScene, ObjectTailIntrusions
from mgdrake.planning.execute import CopyJointPositions
from mgdrake.planning.ik import UnreachableError
from mgdrake.planning.timing import TimedPath, TimePath
from mgdrake.robot import ARM_INSTANCE, HAND_INSTANCE
from systems.lift_episode import BuildLiftEpisode, LiftEpisode, ReachPrefix
from systems.lifting_station import LiftingStationConfig
from systems.object_pose_estimator import ObjectPoseEstimatorConfig

ACQUISITION_MODES = ("off", "close", "look_again", "look_first")
CORRECTIONS = ("program", "follow", "clear", "replan")
GRASP_CORRECTIONS = ("program", "follow")  # the corrections that change the grasp itself
CORRECTED_OBJECTS = ("all", "intruding")
PALM_STEP_SCALE_M = 0.01  # FollowedPreGrasp: a unit of the palm's step, in metres
# Jerk-limited timing of the closing leg (the reach's own acceleration and jerk limits).
CLOSING_ACCELERATION = 3.0  # rad/s^2
CLOSING_JERK = 30.0  # rad/s^3


class AcquisitionError(MgdrakeError, RuntimeError):
    """Closed-loop acquisition cannot run as asked (e.g. a station without cameras)."""


class AcquisitionWarning(UserWarning):
    """A step of the acquisition fell back to the plan (an object not seen, a failed solve)."""


@dataclass
class AcquisitionConfig:
    """Closed-loop acquisition settings.

    Attributes:
        mode: "off" (the lifting controller closes the fingers from where the reach left
            them, in one go with its squeeze), "close" (a closing leg on the plan first) or
            "look_again" (estimate the objects' poses, correct the pre-grasp, then the
            closing leg) or "look_first" (estimate and correct at the reach's approach pose,
            then the rest of the reach onto the corrected pre-grasp).
        estimator: the pose estimator's settings (the look's, and the fit settings of the lift
            controller's tracker).
        program: the corrected pre-grasp's program: the pipeline's, with a strong pull
            towards the warm start and a small trust region, so that it corrects the grasp
            for the objects' new poses rather than searching for another one (at the
            pipeline's weights, a 5 mm move of one cube moved the palm by 18 mm); the exact
            metrics are not measured again (seconds of the exact penetration search).
        correction: how the pre-grasp is corrected for the estimated poses: "program" (the
            Drake program solved again, ``CorrectPreGrasp``) or "follow" (the planned grasp
            moved with its objects, ``FollowedPreGrasp``: the grasp that was chosen, not a
            new solution) or, looking first, "clear" (the planned grasp kept as it is, and only
            the fingers' arrival chosen again for the estimated poses,
            ``ClearedArrivalChange``: the fingers come in clear of where the objects are,
            and the squeeze closes the chosen grasp on them, as the floating hand's does;
            after the reach, ``look_again``, it closes on the plan) or, looking first,
            "replan" (the grasp kept and its arrival cleared as "clear" does, and the rest of
            the reach planned again for the estimated poses, ``ReplannedReachTail``: the
            closing leg's funnel keeps its clearance from where the objects are, not from
            where they were planned).
        correct_above_m: looking first, correct only where the rest of the planned reach
            would come more than this much deeper into the estimated objects than into the
            planned ones (``TailIntrusion``), and play it as planned elsewhere [m]; None:
            correct every time. The other modes do not read it.
        correct_objects: with ``correct_above_m``, which objects the grasp is corrected for
            ("program" and "follow"): "all" (every estimated pose) or "intruding" (only the
            objects that the rest of the planned reach would come more than
            ``correct_above_m`` deeper into, ``ObjectTailIntrusions``; the others keep
            their planned poses, so the grasp does not chase their few millimetres). "clear"
            and "replan" keep the grasp and always clear the way from every estimate.
        finger_speed_radps: the closing leg's largest finger joint speed [rad/s].
        arm_speed_radps: the closing leg's largest arm joint speed [rad/s].
        settle_s: time between the closing leg's end and the lift's start [s].
    """

    mode: str = "off"
    estimator: ObjectPoseEstimatorConfig = field(default_factory=ObjectPoseEstimatorConfig)
    program: ProgramConfig = field(default_factory=lambda: ProgramConfig(
        regularizer_weight=10.0, trust_translation=0.01, trust_rotation=0.1, measure=False))
    correction: str = "program"
    correct_above_m: float | None = None
    correct_objects: str = "all"
    finger_speed_radps: float = 1.0
    arm_speed_radps: float = 0.5
    settle_s: float = 0.1

    @property
    def closes(self) -> bool:
        """A second diagram continues the approach: a closing leg, or the rest of the reach,
        then the lift."""
        return self.mode != "off"

    @property
    def looks_again(self) -> bool:
        """The cameras estimate the objects during the reach (after it, or at its approach
        pose)."""
        return self.mode in ("look_again", "look_first")

    @property
    def looks_first(self) -> bool:
        """The estimate and the correction come at the reach's approach pose."""
        return self.mode == "look_first"

    def Validate(self) -> "AcquisitionConfig":
        """Checks the values; returns self.

        Raises:
            AcquisitionError: an unknown mode or a non-positive speed.
        """
        if self.mode not in ACQUISITION_MODES:
            raise AcquisitionError(f"acquisition.mode must be one of "
                                   f"{', '.join(ACQUISITION_MODES)}, got '{self.mode}'")
        if self.correction not in CORRECTIONS:
            raise AcquisitionError(f"acquisition.correction must be one of "
                                   f"{', '.join(CORRECTIONS)}, got '{self.correction}'")
        if self.correct_above_m is not None and self.correct_above_m < 0:
            raise AcquisitionError(f"acquisition.correct_above_m must be a non-negative "
                                   f"depth, got {self.correct_above_m}")
        if self.correct_objects not in CORRECTED_OBJECTS:
            raise AcquisitionError(f"acquisition.correct_objects must be one of "
                                   f"{', '.join(CORRECTED_OBJECTS)}, got "
                                   f"'{self.correct_objects}'")
        if self.correct_objects == "intruding" and self.correct_above_m is None:
            raise AcquisitionError("acquisition.correct_objects: intruding needs "
                                   "correct_above_m (the depth that says which objects "
                                   "intrude)")
        if min(self.finger_speed_radps, self.arm_speed_radps) <= 0 or self.settle_s < 0:
            raise AcquisitionError("the closing leg's speeds must be positive and its settle "
                                   "non-negative")
        return self


def GraspCorrectionPoses(pregrasp: PreGrasp, X_WO: list[RigidTransform],
                         intrusions: np.ndarray | None, config: AcquisitionConfig
                         ) -> list[RigidTransform]:
    """The object poses that the grasp is corrected for: the estimates ``X_WO``, or with
    ``correct_objects: intruding`` the estimates of the objects whose ``intrusions`` (per
    object, ``ObjectTailIntrusions``) are over ``correct_above_m`` and the planned poses of
    the others (scene order)."""
    if config.correct_objects == "all":
        return list(X_WO)
    return [X if d > config.correct_above_m else o.X_WO
            for X, d, o in zip(X_WO, intrusions, pregrasp.scene.objects)]


def CorrectPreGrasp(pregrasp: PreGrasp, X_WO: list[RigidTransform], *,
                    config: ProgramConfig | None = None) -> tuple[PreGrasp, bool]:
    """The pre-grasp re-planned for objects at ``X_WO`` (``config``: the program's
    settings; default: ``AcquisitionConfig().program``).

    The warm start is the planned pre-grasp with its palm moved by the objects' mean
    displacement (a single moved object: exactly with it); the program then fits the
    fingers to each object.

    Returns:
        (pre-grasp, solved): the program's solution, or, when it fails, the moved warm start
        (``solved`` False; an ``AcquisitionWarning`` says why).
    """
    planned = [o.X_WO.translation() for o in pregrasp.scene.objects]
    shift = np.mean([X.translation() - p for X, p in zip(X_WO, planned)], axis=0)
    start = dataclasses.replace(
        pregrasp, scene=MovedScene(pregrasp.scene, X_WO),
        palm_translation=(np.asarray(pregrasp.palm_translation) + shift).tolist(),
        metrics=dict(pregrasp.metrics))
    result = OptimizePreGrasp(start, config=config or AcquisitionConfig().program)
    if not result.success:
        warnings.warn(f"the corrected pre-grasp's program failed ({result.message}); "
                      f"closing on the moved plan", AcquisitionWarning, stacklevel=2)
        return start, False
    return result.pregrasp, True


def FollowedPreGrasp(planning: MultibodyPlant, q_pregrasp: np.ndarray, pregrasp: PreGrasp,
                     X_WO: list[RigidTransform], *, damping: float = 1e-6) -> PreGrasp:
    """The planned pre-grasp moved with its objects to ``X_WO``, keeping its grasp: one damped
    least-squares step over the palm's translation and the finger joints (each coupled J0
    with its J1) that moves every contact with its own object.

    A contact near the palm (a thumb's proximal link) cannot follow its object on the finger
    joints alone, so the palm moves too; its columns are scaled by ``PALM_STEP_SCALE_M``, so
    a centimetre of palm costs the step as much as a radian of a joint.

    Args:
        planning: the reach's planning plant.
        q_pregrasp: its positions with the palm at the pre-grasp and the grasp's fingers
            (``ArmConfigurationFor``).
        pregrasp: the planned pre-grasp (its contacts say which link touches which object).
        X_WO: the objects' new poses (scene order).
        damping: the least-squares damping.
    """
    context = planning.CreateDefaultContext()
    planning.SetPositions(context, q_pregrasp)
    hand_model = CachedHandModel()
    hand = planning.GetModelInstanceByName(HAND_INSTANCE)
    columns = [planning.GetJointByName(n, hand).position_start() for n in hand_model.finger_joints]
    world = planning.world_frame()
    rows, targets = [], []
    for contacts, obj, X_new in zip(pregrasp.contacts, pregrasp.scene.objects, X_WO):
        X_move = X_new @ obj.X_WO.inverse()
        for link, p_L in zip(contacts.links, np.asarray(contacts.p_L, dtype=float)):
            frame = planning.GetBodyByName(link, hand).body_frame()
            p_W = planning.CalcPointsPositions(context, frame, p_L.reshape(3, 1), world)[:, 0]
            J = (planning.CalcJacobianTranslationalVelocity(
                context, JacobianWrtVariable.kQDot, frame, p_L, world, world)[:, columns]
                if LinkFinger(link) else np.zeros((3, len(columns))))
            rows += list(np.hstack([PALM_STEP_SCALE_M * np.eye(3), J]))
            targets += list(X_move.multiply(p_W) - p_W)
    if not rows:
        return dataclasses.replace(pregrasp, scene=MovedScene(pregrasp.scene, X_WO))
    # Columns 0-2 are the palm's; the fingers' couplings shift by them.
    couplings = [(f + 3, l + 3, r) for f, l, r, _ in hand_model.couplings]
    step = CoupledLeastSquaresStep(rows, np.array(targets), couplings, damping)
    fingers = np.clip(pregrasp.finger_positions + step[3:],
                      planning.GetPositionLowerLimits()[columns],
                      planning.GetPositionUpperLimits()[columns])
    return dataclasses.replace(
        pregrasp, scene=MovedScene(pregrasp.scene, X_WO),
        palm_translation=(np.asarray(pregrasp.palm_translation)
                          + PALM_STEP_SCALE_M * step[:3]).tolist(),
        q=[float(v) for v in fingers], metrics=dict(pregrasp.metrics))


def PlanClosingLeg(*, planning: MultibodyPlant, corrected: PreGrasp,
                   q_planning_now: np.ndarray, config: AcquisitionConfig) -> TimedPath:
    """The timed joint path from the current configuration to the corrected pre-grasp.

    Args:
        planning: the reach's planning plant (the path's coordinates).
        corrected: the corrected pre-grasp.
        q_planning_now: where the arm and hand are now, in planning coordinates.
        config: the closing leg's speeds.

    Raises:
        UnreachableError: the arm cannot put the palm at the corrected pose.
    """
    q_goal = ArmConfigurationFor(planning, q_planning_now, corrected)
    path = PiecewisePolynomial.FirstOrderHold([0.0, 1.0],
                                              np.stack([q_planning_now, q_goal], axis=1))
    n = planning.num_positions()
    speed = np.full(n, config.finger_speed_radps)
    for index in planning.GetJointIndices(planning.GetModelInstanceByName(ARM_INSTANCE)):
        joint = planning.get_joint(index)
        speed[joint.position_start():joint.position_start() + joint.num_positions()] = (
            config.arm_speed_radps)
    limit = np.minimum(planning.GetVelocityUpperLimits(), speed)
    return TimePath(path, max_velocity=limit, max_acceleration=np.full(n, CLOSING_ACCELERATION),
                    max_jerk=np.full(n, CLOSING_JERK))


def AcquisitionTime(approach: LiftEpisode, config: AcquisitionConfig, timed: TimedPath
                    ) -> float:
    """When the acquisition takes over from the first diagram: at the reach's approach pose
    (``look_first``), else after the reach's settle [s]."""
    return ApproachPoseTime(timed) if config.looks_first else approach.start_s


@dataclass
class Acquisition:
    """What the acquisition saw and did.

    Attributes:
        estimated: per object, whether the cameras saw it (else its planned pose was used).
        estimation_error_mm: per object, the distance of the pose it closed on (the
            estimate, or the plan when not estimated) from the simulated truth (simulation
            only: a real cell cannot know it) [mm].
        solved: whether the corrected pre-grasp's program solved (``replan``: whether the
            rest of the reach was planned again; else it was played as planned).
        corrected: whether the pre-grasp was corrected (False: the plan kept, e.g. where
            the rest of the reach stays out of the estimated objects, ``correct_above_m``).
        tail_intrusion_mm: looking first, how much deeper than planned the rest of the
            planned reach comes into the estimated objects (``TailIntrusion``) [mm]; None
            when not checked.
        object_intrusions_mm: the same per object (``ObjectTailIntrusions``) [mm]; None
            when not checked.
        palm_shift_mm: how far the corrected palm pose is from the planned one [mm].
        closing_s: the closing leg's (or the rest of the reach's) duration [s].
        seconds: wall time of estimation, program and planning [s].
    """

    estimated: list[bool]
    estimation_error_mm: list[float]
    solved: bool
    corrected: bool
    tail_intrusion_mm: float | None
    object_intrusions_mm: list[float] | None
    palm_shift_mm: float
    closing_s: float
    seconds: float


def EstimateObjectPoses(episode: LiftEpisode) -> list:
    """The episode's pose estimator's ``ObjectPoseEstimate``s now; an object the cameras
    cannot see keeps its planned pose (with an ``AcquisitionWarning``)."""
    estimator = episode.pose_estimator
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        estimates = estimator.GetOutputPort("object_pose_estimates").Eval(
            estimator.GetMyContextFromRoot(episode.context))
    for w in caught:
        warnings.warn(str(w.message), AcquisitionWarning, stacklevel=2)
    return estimates


def FrictionAndMassOnly(perturbation: Perturbation | None) -> Perturbation | None:
    """The perturbation's friction and mass, with the objects left where they are."""
    if perturbation is None:
        return None
    n = len(perturbation.mass_scale)
    return dataclasses.replace(perturbation, offsets_m=[[0.0, 0.0]] * n, yaws_deg=[0.0] * n)


def AcquireGrasp(approach: LiftEpisode, *, reach, controller: LiftControllerConfig,
                 config: AcquisitionConfig, perturbation: Perturbation | None = None,
                 policy=None, station_config: LiftingStationConfig,
                 meshcat=None, log_period_s: float | None = None,
                 command_log_period_s: float | None = None
                 ) -> tuple[LiftEpisode, Acquisition]:
    """After the approach, estimates, re-plans and builds the closing leg plus the lift (or,
    looking first, the rest of the reach onto the corrected pre-grasp plus the lift).

    Args:
        approach: the reach's episode (``BuildLiftEpisode`` with the reach prefix and a pose
            estimator), simulated to ``AcquisitionTime``: the end of the reach's settle, or
            looking first its approach pose.
        reach: the planned reach (``mgdrake.pipeline.reach.Reach``).
        controller: the lifting controller's settings.
        config: the acquisition's settings.
        perturbation: the trial's (its friction and mass carry over; the objects are where
            the approach left them).
        policy: a learned lifting policy instead of the controller.
        station_config: the station's cameras (the same as the approach's).
        meshcat: the second episode draws into it too.
        log_period_s: log ``lift_heights`` of the second episode.
        command_log_period_s: log the second episode's lifter commands (for the export).

    Returns:
        (the second episode, continuing from the approach's state and time, its ``reach``
        the closing leg; what happened).

    Raises:
        AcquisitionError: the approach has no pose estimator (a station without cameras).

    A corrected palm pose the arm cannot reach falls back to closing on the plan (looking
    first: to the rest of the planned reach), with an ``AcquisitionWarning``.
    """
    if config.looks_again and approach.pose_estimator is None:
        raise AcquisitionError("closed-loop acquisition needs the approach's pose estimator "
                               "(build it with cameras and pose_estimator)")
    start = time.perf_counter()
    plant, context = approach.plant, approach.context
    plant_context = plant.GetMyContextFromRoot(context)
    truth = [plant.EvalBodyPoseInWorld(plant_context, b) for b in approach.object_bodies]
    pregrasp = reach.pregrasp
    intrusions = None
    if config.looks_again:
        estimates = EstimateObjectPoses(approach)
        X_WO = [e.X_WO for e in estimates]
        estimated = [bool(e.estimable) for e in estimates]
        if config.looks_first and config.correct_above_m is not None:
            intrusions = ObjectTailIntrusions(reach, X_WO, from_s=context.get_time())
        keeps_plan = intrusions is not None and intrusions.max() <= config.correct_above_m
    else:
        X_WO = [o.X_WO for o in pregrasp.scene.objects]
        estimated, keeps_plan = [False] * len(X_WO), True
    # Looking again after the reach, "clear" and "replan" close on the plan.
    corrects = not keeps_plan and (config.looks_first
                                   or config.correction in GRASP_CORRECTIONS)
    corrected, solved = pregrasp, True
    if corrects and config.correction in GRASP_CORRECTIONS:
        X_grasp = GraspCorrectionPoses(pregrasp, X_WO, intrusions, config)
        if config.correction == "follow":
            q_planned = ArmConfigurationFor(reach.planning,
                                            reach.timed.Position(reach.timed.duration), pregrasp)
            corrected = FollowedPreGrasp(reach.planning, q_planned, pregrasp, X_grasp)
        else:
            corrected, solved = CorrectPreGrasp(pregrasp, X_grasp, config=config.program)
    q_now = plant.GetPositions(plant_context)
    if config.looks_first:
        # The rest of the reach keeps the first diagram's settle before the lift.
        settle_s = approach.reach.settle_s
        if keeps_plan:
            closing = PlannedReachTail(reach.timed, from_s=context.get_time())
        elif config.correction == "clear":
            closing = ShiftedReachTail(reach.timed, from_s=context.get_time(),
                                       delta=ClearedArrivalChange(reach, X_WO))
        elif config.correction == "replan":
            closing, solved = _ReplannedOrPlanned(reach, X_WO, from_s=context.get_time())
        else:
            closing, corrected, solved = _RestOfReach(reach, corrected, solved,
                                                      from_s=context.get_time())
    else:
        closing, corrected, solved = _ClosingLeg(plant, q_now, reach, corrected, solved,
                                                 config)
        settle_s = config.settle_s
    lift = BuildLiftEpisode(
        pregrasp=corrected, hand="arm", controller=controller,
        perturbation=FrictionAndMassOnly(perturbation), station_config=station_config,
        policy=policy, meshcat=meshcat, log_period_s=log_period_s, q_start=q_now,
        command_log_period_s=command_log_period_s, tracker_estimator=config.estimator,
        reach=ReachPrefix(planning=reach.planning, timed=closing, settle_s=settle_s,
                          start_s=context.get_time()))
    lift.plant.SetVelocities(lift.plant.GetMyMutableContextFromRoot(lift.context),
                             plant.GetVelocities(plant_context))
    return lift, Acquisition(
        estimated=estimated,
        estimation_error_mm=[1000.0 * float(np.linalg.norm(X.translation() - T.translation()))
                             for X, T in zip(X_WO, truth)],
        solved=bool(solved),
        corrected=corrects,
        tail_intrusion_mm=None if intrusions is None else 1000.0 * float(intrusions.max()),
        object_intrusions_mm=None if intrusions is None else [1000.0 * float(d)
                                                              for d in intrusions],
        palm_shift_mm=1000.0 * float(np.linalg.norm(
            corrected.X_WH.translation() - pregrasp.X_WH.translation())),
        closing_s=closing.duration, seconds=time.perf_counter() - start)


def _ClosingLeg(plant, q_now, reach, corrected: PreGrasp, solved: bool,
                config: AcquisitionConfig) -> tuple[TimedPath, PreGrasp, bool]:
    """(closing leg, the pre-grasp it ends on, solved): onto ``corrected``, or onto the plan
    when the arm cannot reach it."""
    q_planning_now = CopyJointPositions(source=plant, target=reach.planning, q_source=q_now,
                                        q_target=reach.timed.Position(reach.timed.duration))
    try:
        return PlanClosingLeg(planning=reach.planning, corrected=corrected,
                              q_planning_now=q_planning_now, config=config), corrected, solved
    except UnreachableError as e:
        warnings.warn(f"{e}; closing on the plan", AcquisitionWarning, stacklevel=3)
        closing = PlanClosingLeg(planning=reach.planning, corrected=reach.pregrasp,
                                 q_planning_now=q_planning_now, config=config)
        return closing, reach.pregrasp, False


def _ReplannedOrPlanned(reach, X_WO: list[RigidTransform], *, from_s: float
                        ) -> tuple[TimedPath, bool]:
    """(the rest of the reach planned again for ``X_WO``, True), or, where no path is
    found, (the rest of the planned reach, False) with an ``AcquisitionWarning``."""
    try:
        return ReplannedReachTail(reach, X_WO), True
    except UnreachableError as e:
        warnings.warn(f"{e}; the rest of the reach as planned", AcquisitionWarning,
                      stacklevel=3)
        return PlannedReachTail(reach.timed, from_s=from_s), False


def _RestOfReach(reach, corrected: PreGrasp, solved: bool, *, from_s: float
                 ) -> tuple[TimedPath, PreGrasp, bool]:
    """(the rest of the reach from ``from_s``, the pre-grasp it ends on, solved): shifted onto
    ``corrected``, or as planned when the arm cannot reach it."""
    q_end = reach.timed.Position(reach.timed.duration)
    try:
        delta = ReachCorrection(reach.planning, q_end, reach.pregrasp, corrected)
    except UnreachableError as e:
        warnings.warn(f"{e}; the rest of the reach as planned", AcquisitionWarning,
                      stacklevel=3)
        corrected, solved, delta = reach.pregrasp, False, np.zeros_like(q_end)
    return ShiftedReachTail(reach.timed, from_s=from_s, delta=delta), corrected, solved
