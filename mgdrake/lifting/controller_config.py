"""``LiftControllerConfig``: every parameter of the lifting controllers, as typed YAML.

One dataclass serves the three controllers run side by side (``direct``, ``squeeze``,
``model_based``); each uses the fields its docstring names. ``policy`` names the learned
lifting policy (``systems/lift_policy.py``, loaded from a checkpoint by the episode runner):
by default the vision student (``STUDENT_CHECKPOINT``, which needs the cameras), in the
pipeline and the lift evaluation alike; ``teacher`` runs the state-based teacher
(``TEACHER_CHECKPOINT``) the same way. Of this config a policy uses only the episode length
(``duration_s``, unless the policy's own config sets one). Timeline of an episode:

    0 ──squeeze_s──► lift_s (base rises lift_height_m, minimum-jerk) ──► hold_s ──► end

Load with ``LiftControllerConfig.from_yaml(text)`` (``pydrake.common.yaml.yaml_load_typed``).
"""

from dataclasses import dataclass

from pydrake.common.yaml import yaml_dump_typed

import mgdrake
from mgdrake.errors import MgdrakeError
from mgdrake.typed_yaml import LoadTypedYaml

CONTROLLERS = ("direct", "squeeze", "model_based")  # the model-based family ("all")
POLICY = "policy"  # the learned policy (LiftPolicySystem from a checkpoint)
TEACHER = "teacher"  # a policy run from the state-based teacher's checkpoint, by name
POLICY_CHECKPOINTS = mgdrake.CHECKPOINTS_DIR / "lift_policy"
TEACHER_CHECKPOINT = POLICY_CHECKPOINTS / "teacher_residual"  # the trained state-based teacher
STUDENT_CHECKPOINT = POLICY_CHECKPOINTS / "student"  # the vision student (DAgger): ``policy``
# The checkpoint each learned controller's name runs unless another is named, in every app
# (plan_and_lift, evaluate --lift and --end-to-end): ``policy`` is the vision student.
LEARNED_CHECKPOINTS = {POLICY: STUDENT_CHECKPOINT, TEACHER: TEACHER_CHECKPOINT}
# An untrained state-based policy: a small, fast checkpoint for tests, reached only by naming
# it (never a default; tests/test_learned_controllers.py checks that no code names it).
SMOKE_TEST_CHECKPOINT = POLICY_CHECKPOINTS / "teacher"


class ControllerConfigError(MgdrakeError, ValueError):
    """A lifting-controller configuration is invalid."""


# Where the model-based controller reads the objects' poses (LiftControllerConfig.object_poses).
OBJECT_POSE_SOURCES = ("privileged", "estimated")
# Where its grasp-force QP takes the contact normals (LiftControllerConfig.contact_normals).
CONTACT_NORMALS = ("planned", "surface", "link")


@dataclass
class LiftControllerConfig:
    """Parameters of the lifting controllers.

    Attributes:
        controller: "direct" (hold the pre-grasp joints and lift: the paper's "w/o RL"),
            "squeeze" (constant closing offsets along the contact normals, then lift) or
            "model_based" (grasp-force QP per object mapped to joint torques, then lift), or
            "policy" (the learned policy; see the module docstring).
        rate_hz: control rate; the controller is a periodic discrete update.
        squeeze_s: time over which the squeeze ramps up before the lift starts [s].
        lift_height_m: how far the palm rises [m] (the paper trains towards 15 cm).
        lift_s: duration of the lift (minimum-jerk profile) [s].
        hold_s: time held at the top before the episode ends [s].
        squeeze_offset_rad: squeeze: the largest joint-target offset of each finger, along
            the joint-space direction that closes its contacts onto their object [rad].
        closing_offset_rad: model_based: a squeeze-like closing offset added to the QP's
            targets (0: the QP's forces alone) [rad].
        min_normal_force_n: model_based: the QP's minimum normal force per contact [N].
        design_friction: model_based: the friction coefficient the QP assumes (keep it below
            the lowest expected hand-object friction) [-].
        pyramid_sides: model_based: facets of the linearised friction cones.
        torque_margin: model_based: fraction of each finger's effort limit it may command.
        max_offset_rad: model_based: joint targets stay within this of the pre-grasp [rad].
        closing_lead_s: the time in which every finger should cover its distance from where
            the squeeze finds it to the pre-grasp's joints: over the squeeze's first
            ``closing_lead_s`` each finger's target leads the pre-grasp's joints by the
            distance times 1 / (exp(closing_lead_s / lag) - 1), the lead that brings a servo
            with that lag (``mgdrake.station.ServoLagTimes``: 0.1-0.2 s for the fingers) there
            in that time, so that fingers a reach left millimetres off their contacts close
            onto them together and fast, as from the contacts; a finger that starts at the
            pre-grasp gets no lead (0: no lead; 0.15 s lifted a little more on the
            transfer benchmark, ``benchmarks/RESULTS.md``) [s].
        start_time_s: simulation time at which the squeeze starts; before it the controller
            holds the pre-grasp (``apps/plan_and_lift.py`` starts it after the reach) [s].
        object_poses: model_based: where the grasp-force QP reads the objects' poses:
            "privileged" (the plant's true state) or "estimated" (the ``object_poses`` input,
            an ``ObjectPoseEstimator`` tracking the objects in the cameras; a real cell has
            only this).
        pose_update_period_s: "estimated": the estimator's tracking period, from the
            squeeze's start (the pipeline's ``LiftRequest`` tracks at the control rate
            through the lift, which lifted more, at 30 times the renders) [s].
        track_through_lift: "estimated": the tracker keeps estimating through the lift and
            the hold, each update seeded by the last estimates moved with the palm; False:
            it estimates over the squeeze only, and the held objects are then taken to move
            with the palm.
        contact_normals: model_based: the grasp-force QP's contact normals: "planned" (the
            pre-grasp's, turned with the object's pose) or "surface" (the object's surface
            normal nearest each contact point where the contact link is now, in the object's
            pose: a turn of a round object about its axis, which a partial view does not fix,
            then changes nothing, and a contact that slid takes the normal where it is) or
            "link" (the pre-grasp's normal held fixed in the frame of the link that makes the
            contact, as a hand that feels its contacts would take it: the normals no longer
            depend on the object's pose, only the object's centre of mass does).
    """

    controller: str = "model_based"
    rate_hz: float = 50.0
    squeeze_s: float = 0.3
    lift_height_m: float = 0.15
    lift_s: float = 1.0
    hold_s: float = 0.5
    squeeze_offset_rad: float = 0.4
    closing_offset_rad: float = 0.2
    min_normal_force_n: float = 6.0
    design_friction: float = 0.6
    pyramid_sides: int = 8
    torque_margin: float = 0.95
    max_offset_rad: float = 0.8
    closing_lead_s: float = 0.15
    start_time_s: float = 0.0
    object_poses: str = "privileged"
    pose_update_period_s: float = 0.1
    track_through_lift: bool = False
    contact_normals: str = "planned"

    @property
    def duration_s(self) -> float:
        """The episode's length: squeeze, lift, hold."""
        return self.squeeze_s + self.lift_s + self.hold_s

    @property
    def needs_cameras(self) -> bool:
        """Whether the controller reads the cameras (its object poses estimated from them)."""
        return self.object_poses == "estimated"

    def Validate(self) -> "LiftControllerConfig":
        """Checks the values; returns self.

        Raises:
            ControllerConfigError: an unknown controller or a non-positive duration or rate.
        """
        if self.controller not in (*CONTROLLERS, POLICY):
            raise ControllerConfigError(f"unknown controller '{self.controller}': choose one "
                                        f"of {', '.join((*CONTROLLERS, POLICY))}")
        if self.rate_hz <= 0 or self.squeeze_s <= 0 or self.lift_s <= 0 or self.hold_s < 0:
            raise ControllerConfigError("rate_hz, squeeze_s and lift_s must be positive and "
                                        "hold_s non-negative")
        if self.object_poses not in OBJECT_POSE_SOURCES:
            raise ControllerConfigError(f"object_poses must be one of "
                                        f"{', '.join(OBJECT_POSE_SOURCES)}, got "
                                        f"'{self.object_poses}'")
        if not 0.0 <= self.closing_lead_s <= self.squeeze_s:
            raise ControllerConfigError(f"closing_lead_s must lie in [0, squeeze_s = "
                                        f"{self.squeeze_s}], got {self.closing_lead_s}")
        if self.pose_update_period_s <= 0:
            raise ControllerConfigError("pose_update_period_s must be positive")
        if self.contact_normals not in CONTACT_NORMALS:
            raise ControllerConfigError(f"contact_normals must be one of "
                                        f"{', '.join(CONTACT_NORMALS)}, got "
                                        f"'{self.contact_normals}'")
        return self

    def to_yaml(self) -> str:
        return yaml_dump_typed(self)

    @staticmethod
    def from_yaml(text: str) -> "LiftControllerConfig":
        return LoadTypedYaml(LiftControllerConfig, text, error=ControllerConfigError,
                             what="lifting-controller").Validate()
