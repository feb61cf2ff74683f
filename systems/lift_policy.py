"""``LiftPolicySystem``: a learned lifting policy (torch) as a Diagram-composable LeafSystem.

The policy runs in a periodic discrete update at ``PolicyConfig.rate_hz`` (50 Hz by
default); every output is read from the discrete state, so no output has direct
feedthrough and the simulator calls the network 50 times per simulated second (see
``docs/ARCHITECTURE.md``). With ``PolicyConfig.action_hold_s`` the network acts only every that many
seconds and its action is held in between; the commands are still written every period.

Ports:

- input ``state``: the station plant's full multibody state (the station's ``state``
  output). The policy copies it into a private plant context and reads the hand joints and
  the palm pose from it (Table I). The teacher also reads the objects' poses and
  velocities from it: that is the teacher's object state, so there is no separate
  ``object_state`` port. The student's observation has no object rows, so the object
  entries of ``state`` never reach its network.
- input ``contact_results``: the station's contact results (fingertip wrenches of Table I).
- input ``point_cloud`` (student only): the fused scene cloud (the station's
  ``point_cloud`` output, world frame).
- inputs ``reference.hand.desired_state`` and ``reference.base.desired_state`` (floating) or
  ``reference.arm.desired_state`` (arm) (``PolicyConfig.residual`` only): the reference
  controller's commands (``LiftController``'s outputs of the same names without
  ``reference.``).
- outputs ``hand.desired_state`` (20 hand actuators, [q_d, v_d]), ``base.desired_state``
  (floating) or ``arm.desired_state`` (arm) (6 joints, [q_d, v_d]), and ``action`` (the last
  command: 18 actuated finger targets then the 6 base coordinates, Table I's
  ``last_action``).

Action mapping (a = the network's 24 outputs, clipped to [-1, 1]):

- fingers: q_d[k] = q_pregrasp[k] + ``finger_residual_rad`` * a[k] for the 18 actuated
  finger joints, clipped to the joint limits; the two wrist targets stay at 0; v_d = 0.
- base: the floating base's six joints (x, y, z, yaw, pitch, roll:
  ``mgdrake.lifting.arm_twist.FLOATING_DRIVEN``) move at rates speed * a[18:24]
  (``base_linear_speed_mps`` for x, y, z, ``base_angular_speed_radps`` for the rotations):
  each period their targets move by dt * rates and v_d = rates. On the arm station the same
  six entries are the base coordinates of the hand's forearm-fixed frame that the floating
  base would move (``ArmBaseEmulation``), turned into UR10e joint targets and velocities
  by differential IK, so a policy trained on the floating hand moves the hand the same way
  on the arm.
- residual (``PolicyConfig.residual``): the same, on top of the reference controller: the
  finger targets are the reference's finger targets + ``finger_residual_rad`` * a[k] (the
  wrists follow the reference), the base targets are the reference's (on the arm: the base
  coordinates of the reference's arm targets) plus the rates integrated since the start (a
  separate discrete state), and v_d is the reference's velocity plus the rates' (mapped to
  the arm). Both systems update at the same instants, so the policy uses the reference's
  command of the previous period (one control period, 20 ms, old). A zero action gives the
  reference's commands.
- ``action`` and the observation's ``last_action`` hold the base coordinates on both
  stations, so the policy sees the same quantities on either.

``start_time_s`` delays the first update (``apps/plan_and_lift.py`` runs the policy after
the arm's reach); until then the outputs hold the initial command.

For PPO, pass ``seed`` (sampled, reproducible actions instead of the mean) and a
``step_hook`` that receives each action's plant context, observation, action, log-prob
and value. For DAgger, ``action_override`` may replace any of the network's actions with
an expert's (``mgdrake.learning.dagger``).

Threads: the network is evaluated on one observation at a time, which torch's intra-op
thread pool slows down, badly on a loaded CPU (``mgdrake.torch_threads``: 0.03 ms with one
thread, 29 ms with two on a busy 2-core machine). mgdrake's apps set one thread; a program
of your own that steps this system should call ``torch.set_num_threads(1)`` (or
``mgdrake.torch_threads.UseTorchThreads()``) unless it needs torch's threads elsewhere.
"""

from collections.abc import Callable
from dataclasses import replace

import numpy as np
import torch
from pydrake.all import (
    AbstractValue,
    BasicVector,
    ContactResults,
    Context,
    Diagram,
    DiagramBuilder,
    DiscreteValues,
    EventStatus,
    LeafSystem,
    MultibodyPlant,
    PointCloud,
)

from mgdrake.errors import MgdrakeError
from mgdrake.grasp.pregrasp import PreGrasp
from mgdrake.lifting.arm_twist import (
    FLOATING_DRIVEN,
    ArmBaseEmulation,
    BaseCoordinates,
    BasePose,
)
from mgdrake.lifting.contacts import HandActuation
from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.lifting.observations import ObservationBuilder, ObservationGoals
from mgdrake.lifting.policy import ACTION_SIZE, LiftPolicy
from mgdrake.robot import ARM_INSTANCE, BASE_INSTANCE, WRIST_JOINTS
from mgdrake.station import RequireFiniteState
from systems.lift_controller import NUM_DRIVEN, NUM_HAND, LiftController
from systems.lifting_station import LiftingStationPlant


class PolicyInputError(MgdrakeError, RuntimeError):
    """A required input of ``LiftPolicySystem`` is not connected."""


def SubsamplePoints(points: np.ndarray, count: int) -> np.ndarray:
    """``count`` points of an (N, 3) cloud: evenly strided, repeated when N < count.

    An empty cloud gives zeros (the PointNet then sees only the origin).
    """
    points = np.asarray(points, float).reshape(-1, 3)
    if len(points) == 0:
        return np.zeros((count, 3))
    return points[np.linspace(0, len(points) - 1, count).round().astype(int)]


class LiftPolicySystem(LeafSystem):
    """Runs a ``LiftPolicy`` at its control rate (see the module docstring).

    Args:
        plant: the station's finalized plant (``LiftingStationPlant(station)``).
        policy: the network (e.g. ``LoadPolicyCheckpoint(dir)``); its config gives the rate,
            the variant and the action mapping (``residual``: on a reference controller's
            commands, with the ``reference.*`` inputs).
        pregrasp: the pre-grasp the episode starts from (the goals and, unless residual, the
            finger residuals' origin).
        q_start: the plant's full position vector at the start (hand at the pre-grasp).
        hand_variant: "floating" or "arm".
        seed: None: deterministic (mean) actions; an int: sampled actions from a torch
            generator seeded with it (PPO rollouts).
        step_hook: called after every network action (every update unless
            ``action_hold_s``) as ``step_hook(plant_context, observation,
            action, log_prob, value)``; ``plant_context`` is the policy's private plant
            context at the update's time and state; ``observation`` is ``ObservationBuilder.Compute``'s
            dict and ``action`` the unclipped network output.
        action_override: called whenever the network would act, before it, as
            ``action_override(plant_context, observation)``; when it returns an action (24,)
            that action is applied instead (the network is not run; the hook then gets NaN
            log-prob and value); None lets the network act.
        start_time_s: time of the first update [s]; the outputs hold the initial command
            until then.
    """

    def __init__(self, plant: MultibodyPlant, *, policy: LiftPolicy, pregrasp: PreGrasp,
                 q_start: np.ndarray, hand_variant: str = "floating", seed: int | None = None,
                 step_hook: Callable | None = None, action_override: Callable | None = None,
                 start_time_s: float = 0.0):
        super().__init__()
        if hand_variant not in ("floating", "arm"):
            raise MgdrakeError(f"unknown hand variant '{hand_variant}': choose floating or arm")
        self._policy = policy.eval()
        config = policy.config
        self._config = config
        self._plant = plant
        self._context = plant.CreateDefaultContext()
        self._period = 1.0 / config.rate_hz
        self._hook = step_hook
        self._override = action_override
        self._generator = None
        if seed is not None:
            self._generator = torch.Generator().manual_seed(int(seed))
        act = HandActuation(plant)
        self._lower, self._upper = act.lower, act.upper
        q_start = np.asarray(q_start, float)
        # The wrist is held where the episode starts it: zero on the floating hand, where
        # the reach's IK put it on the arm (commanding zero there turned the palm).
        self._q_pre = q_start[[a.joint().position_start() for a in act.actuators]]
        self._fingers = np.array([k for k, name in enumerate(act.joint_names)
                                  if name not in WRIST_JOINTS])
        if len(self._fingers) + NUM_DRIVEN != ACTION_SIZE:
            raise MgdrakeError(f"the hand has {len(self._fingers)} actuated finger joints; "
                               f"the policy's action expects {ACTION_SIZE - NUM_DRIVEN}")
        instance = plant.GetModelInstanceByName(
            BASE_INSTANCE if hand_variant == "floating" else ARM_INSTANCE)
        driven = [plant.get_joint_actuator(i).joint()
                  for i in plant.GetJointActuatorIndices(instance)]
        q_driven = q_start[[j.position_start() for j in driven]]
        self._arm = None
        if hand_variant == "arm":
            self._arm = ArmBaseEmulation(plant, q_start)
            base = BaseCoordinates(self._arm.BasePoseAt(q_driven))
        elif tuple(j.name() for j in driven) != FLOATING_DRIVEN:
            raise MgdrakeError(f"the floating base's actuators {[j.name() for j in driven]} "
                               f"are not in the policy's order {FLOATING_DRIVEN}")
        else:
            base = q_driven
        self._speed = np.repeat([config.base_linear_speed_mps,
                                 config.base_angular_speed_radps], 3)
        object_names = pregrasp.scene.InstanceNames()
        if config.variant == "teacher" and len(object_names) != config.num_objects:
            raise MgdrakeError(f"the teacher policy was built for {config.num_objects} "
                               f"objects; the scene has {len(object_names)}")
        self._observations = ObservationBuilder(
            plant, object_names=object_names, goals=ObservationGoals.FromPreGrasp(pregrasp),
            variant=config.variant)

        self._state_port = self.DeclareVectorInputPort("state", plant.num_multibody_states())
        self._contact_port = self.DeclareAbstractInputPort(
            "contact_results", AbstractValue.Make(ContactResults()))
        self._cloud_port = None
        if config.sees_point_cloud:
            self._cloud_port = self.DeclareAbstractInputPort(
                "point_cloud", AbstractValue.Make(PointCloud()))
        driven_name = "base.desired_state" if hand_variant == "floating" else "arm.desired_state"
        self._reference_ports = None
        if config.residual:
            self._reference_ports = (
                self.DeclareVectorInputPort("reference.hand.desired_state", 2 * NUM_HAND),
                self.DeclareVectorInputPort(f"reference.{driven_name}", 2 * NUM_DRIVEN))
        initial = np.concatenate([self._q_pre, np.zeros(NUM_HAND), q_driven,
                                  np.zeros(NUM_DRIVEN)])
        self._command = self.DeclareDiscreteState(initial)
        self._base = self.DeclareDiscreteState(base)  # the commanded base coordinates
        self._offset = None
        if config.residual:  # the integrated base rates, added to the reference's targets
            self._offset = self.DeclareDiscreteState(NUM_DRIVEN)
        # The network's last action and the number of updates so far (``action_hold_s``).
        self._held = self.DeclareDiscreteState(ACTION_SIZE + 1)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, start_time_s, self._Update)
        self.DeclareVectorOutputPort("hand.desired_state", 2 * NUM_HAND, self._CalcHand,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort(driven_name, 2 * NUM_DRIVEN, self._CalcDriven,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("action", ACTION_SIZE, self._CalcAction,
                                     prerequisites_of_calc={self.xd_ticket()})

    def _Update(self, context: Context, discrete_state: DiscreteValues) -> EventStatus:
        command = context.get_discrete_state(self._command).value()
        held = context.get_discrete_state(self._held).value()
        count = int(round(held[-1]))
        decides = count % self._config.hold_updates == 0
        if decides:
            observation, action, log_prob, value = self._Decide(context, command)
        else:
            action = held[:-1]
        discrete_state.get_mutable_vector(self._held).SetFromVector(
            np.concatenate([action, [count + 1]]))
        self._Command(context, discrete_state, command, np.clip(action, -1.0, 1.0))
        if decides and self._hook is not None:
            self._hook(self._context, observation, action, log_prob, value)
        return EventStatus.Succeeded()

    def _Decide(self, context: Context, command: np.ndarray
                ) -> tuple[dict, np.ndarray, float, float]:
        """(observation, action, log-prob, value) of the network (or the override) now."""
        if not self._contact_port.HasValue(context):
            raise PolicyInputError("LiftPolicySystem: connect the station's 'contact_results' "
                                   "output to the policy's 'contact_results' input")
        self._context.SetTime(context.get_time())
        self._plant.SetPositionsAndVelocities(self._context, RequireFiniteState(
            self._state_port.Eval(context), context.get_time()))
        cloud = None
        if self._cloud_port is not None:
            if not self._cloud_port.HasValue(context):
                raise PolicyInputError("LiftPolicySystem (student): connect the station's "
                                       "'point_cloud' output (needs cameras) to the policy's "
                                       "'point_cloud' input")
            cloud = self._cloud_port.Eval(context).xyzs().T
        observation = self._observations.Compute(
            self._context, contact_results=self._contact_port.Eval(context),
            hand_command=command[:2 * NUM_HAND],
            last_action=self._Action(command, context.get_discrete_state(self._base).value()),
            scene_points_W=cloud)
        points = None
        if cloud is not None:
            points = SubsamplePoints(observation["points"], self._config.num_points)
        action = None
        if self._override is not None:
            action = self._override(self._context, observation)
        if action is None:
            action, log_prob, value = self._policy.Act(observation["vector"], points,
                                                       generator=self._generator)
        else:
            action, log_prob, value = np.asarray(action, float), float("nan"), float("nan")
        return observation, action, log_prob, value

    def _Command(self, context: Context, discrete_state: DiscreteValues, command: np.ndarray,
                 a: np.ndarray) -> None:
        """Writes the commands (and the base states) for the clipped action ``a``."""
        rates = self._speed * a[len(self._fingers):]
        q_command = command[2 * NUM_HAND:2 * NUM_HAND + NUM_DRIVEN]
        if self._reference_ports is None:
            q_hand = self._q_pre.copy()
            base = context.get_discrete_state(self._base).value() + self._period * rates
            q_driven, v_driven = self._Driven(q_command, base, rates)
        else:
            hand_port, driven_port = self._reference_ports
            if not (hand_port.HasValue(context) and driven_port.HasValue(context)):
                raise PolicyInputError("LiftPolicySystem (residual): connect the reference "
                                       "controller's outputs to the policy's "
                                       f"'{hand_port.get_name()}' and "
                                       f"'{driven_port.get_name()}' inputs")
            reference = driven_port.Eval(context)
            offset = (context.get_discrete_state(self._offset).value()
                      + self._period * rates)
            discrete_state.get_mutable_vector(self._offset).SetFromVector(offset)
            q_hand = hand_port.Eval(context)[:NUM_HAND].copy()
            q_reference = reference[:NUM_DRIVEN]
            if self._arm is not None:
                q_reference_base = BaseCoordinates(self._arm.BasePoseAt(q_reference))
            else:
                q_reference_base = q_reference
            base = q_reference_base + offset
            q_driven, v_driven = self._Driven(q_reference, base, rates)
            v_driven = v_driven + reference[NUM_DRIVEN:]
        q_hand[self._fingers] += self._config.finger_residual_rad * a[:len(self._fingers)]
        q_hand = np.clip(q_hand, self._lower, self._upper)
        discrete_state.get_mutable_vector(self._command).SetFromVector(
            np.concatenate([q_hand, np.zeros(NUM_HAND), q_driven, v_driven]))
        discrete_state.get_mutable_vector(self._base).SetFromVector(base)

    def _Driven(self, q_from: np.ndarray, base: np.ndarray, rates: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """(q_d, v_d) of the driven joints that put the base at ``base``, moving at ``rates``.

        Floating: the base coordinates are the joints. Arm: IK from ``q_from``.
        """
        if self._arm is None:
            return base.copy(), rates
        q_driven = self._arm.ArmTargets(q_from, BasePose(base))
        return q_driven, self._arm.ArmVelocities(q_driven, rates)

    def _Action(self, command: np.ndarray, base: np.ndarray) -> np.ndarray:
        return np.concatenate([command[self._fingers], base])

    def _CalcHand(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state(self._command).value()[:2 * NUM_HAND])

    def _CalcDriven(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state(self._command).value()[2 * NUM_HAND:])

    def _CalcAction(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._Action(context.get_discrete_state(self._command).value(),
                                          context.get_discrete_state(self._base).value()))


def AddLiftPolicy(builder: DiagramBuilder, *, station: Diagram, policy: LiftPolicy,
                  pregrasp: PreGrasp, q_start: np.ndarray, hand_variant: str,
                  reference: LiftControllerConfig | None = None, start_time_s: float = 0.0,
                  seed: int | None = None, step_hook: Callable | None = None,
                  action_override: Callable | None = None,
                  name: str = "lift_policy") -> LiftPolicySystem:
    """Adds a ``LiftPolicySystem`` for a lifting station and connects its inputs.

    The policy reads the station's ``state``, ``contact_results`` and (student)
    ``point_cloud``; a residual policy also gets its reference controller, a model-based
    ``LiftController`` added here (named ``{name}.reference``) with ``reference``'s settings
    and the same ``start_time_s``. The caller connects the policy's outputs.

    Args:
        builder: the diagram builder that holds ``station``.
        station: a lifting station (``systems.lifting_station.MakeLiftingStation``).
        policy: the network.
        pregrasp: the pre-grasp the lift starts from.
        q_start: the station plant's positions when the policy starts.
        hand_variant: "floating" or "arm".
        reference: the residual policy's reference controller settings (default: the
            model-based controller's defaults).
        start_time_s: when the policy (and its reference) start [s].
        seed: sampled actions from this seed (None: mean actions).
        step_hook, action_override: see ``LiftPolicySystem``.
        name: the policy system's name.

    Returns:
        The added policy system.
    """
    plant = LiftingStationPlant(station)
    system = builder.AddNamedSystem(name, LiftPolicySystem(
        plant, policy=policy, pregrasp=pregrasp, q_start=q_start, hand_variant=hand_variant,
        seed=seed, step_hook=step_hook, action_override=action_override,
        start_time_s=start_time_s))
    builder.Connect(station.GetOutputPort("state"), system.GetInputPort("state"))
    builder.Connect(station.GetOutputPort("contact_results"),
                    system.GetInputPort("contact_results"))
    if system.HasInputPort("point_cloud"):
        builder.Connect(station.GetOutputPort("point_cloud"), system.GetInputPort("point_cloud"))
    if policy.config.residual:
        config = replace(reference or LiftControllerConfig(), controller="model_based",
                         start_time_s=start_time_s)
        controller = builder.AddNamedSystem(f"{name}.reference", LiftController(
            plant, pregrasp=pregrasp, config=config, q_start=q_start,
            hand_variant=hand_variant))
        builder.Connect(station.GetOutputPort("state"), controller.GetInputPort("state"))
        for port in ("hand.desired_state", "base.desired_state", "arm.desired_state"):
            if system.HasInputPort(f"reference.{port}"):
                builder.Connect(controller.GetOutputPort(port),
                                system.GetInputPort(f"reference.{port}"))
    return system
