"""The Drake station: ``Scenario`` (typed YAML) and ``MakeStation(scenario) -> Diagram``.

The station holds a MultibodyPlant (SAP, point contact, ``time_step`` from the scenario),
its SceneGraph, the table, the scene's objects, and either the floating hand (variant
``floating``: the hand on a PD-actuated 6-DoF base, for synthesis and lifting) or the
UR10e with the hand on its flange (variant ``arm``). Every actuator is a Drake
PD-controlled actuator with gravity feed-forward. Exported ports:

- inputs ``hand.desired_state`` (20 hand actuators: [q_d, v_d]) and ``base.desired_state``
  (floating variant, 6 base joints) or ``arm.desired_state`` (arm variant, 6 arm joints);
- outputs ``state``, ``hand.state``, ``body_poses``, ``contact_results``, ``query_object``.

An unconnected desired-state port leaves its PD controllers inactive; use
``FixDesiredStatesToDefaults`` to hold the default pose.
"""

from dataclasses import dataclass, field

import numpy as np
from pydrake.all import (
    AddMultibodyPlant,
    BasicVector,
    Context,
    Diagram,
    DiagramBuilder,
    LeafSystem,
    Meshcat,
    MeshcatVisualizer,
    MultibodyPlant,
    MultibodyPlantConfig,
    PdControllerGains,
    RigidTransform,
    RollPitchYaw,
)
from pydrake.common.yaml import yaml_dump_typed

from mgdrake.errors import ScenarioError, SimulationDivergedError
from mgdrake.hand.urdf import LoadUrdf
from mgdrake.objects import AddObject
from mgdrake.robot import (
    ARM_INSTANCE,
    BASE_INSTANCE,
    BASE_JOINTS,
    HAND_INSTANCE,
    HAND_URDF,
    PALM_LINK,
    WRIST_JOINTS,
    AddRobot,
    FingerJointNames,
)
from mgdrake.scene import TabletopScene
from mgdrake.typed_yaml import LoadTypedYaml


def _DefaultPlantConfig() -> MultibodyPlantConfig:
    # Drake's defaults (lagged, hydroelastic) drop grasped objects or run 4-5x slower.
    return MultibodyPlantConfig(time_step=0.01, discrete_contact_approximation="sap",
                                contact_model="point")


@dataclass
class Scenario:
    """Everything needed to build a station; loads from YAML with ``Scenario.from_yaml``.

    Attributes:
        hand: "floating" (hand on a 6-DoF PD base) or "arm" (UR10e + hand).
        plant_config: Drake plant settings; SAP and point contact by default.
        scene: the objects on the table.
        palm_translation: p_WH of the floating hand's initial palm pose [m].
        palm_rpy_deg: R_WH of the initial palm pose as roll-pitch-yaw [deg]; the default
            faces the palm down with the fingers along +x.
        finger_positions: initial 22 finger joints (HandModel order); None: the open hand.
        arm_positions: initial UR10e joints [rad] (arm variant); the default is an IK
            solution that holds the open hand palm-down 25 cm above the table centre, fingers
            along +x.
        wrist_kp: proportional gain [N m/rad] of the wrist joints' servos, both variants (at
            zero on the floating hand, where the base carries the palm pose; where the
            reach's IK put them on the arm). The model's own servo gain, 5, lets the palm
            sag under load and turn when the fingers squeeze.
        wrist_kd: the matching derivative gain [N m s/rad].
    """

    hand: str = "floating"
    plant_config: MultibodyPlantConfig = field(default_factory=_DefaultPlantConfig)
    scene: TabletopScene = field(default_factory=TabletopScene)
    palm_translation: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.25])
    palm_rpy_deg: list[float] = field(default_factory=lambda: [90.0, 0.0, 90.0])
    finger_positions: list[float] | None = None
    arm_positions: list[float] = field(
        default_factory=lambda: [-0.5334, -1.7279, 2.5436, -0.816, 1.0364, 0.0])
    wrist_kp: float = 500.0
    wrist_kd: float = 5.0

    @property
    def X_WH(self) -> RigidTransform:
        return RigidTransform(RollPitchYaw(np.radians(self.palm_rpy_deg)),
                              np.asarray(self.palm_translation, float))

    def to_yaml(self) -> str:
        return yaml_dump_typed(self)

    @staticmethod
    def from_yaml(text: str) -> "Scenario":
        return LoadTypedYaml(Scenario, text, error=ScenarioError, what="scenario")


def AddSceneObjects(plant: MultibodyPlant, *, scene: TabletopScene) -> list:
    """Adds each scene object as a free body with its default pose X_WO; returns the bodies."""
    bodies = []
    for obj, spec, name in zip(scene.objects, scene.Specs(), scene.InstanceNames()):
        body = AddObject(plant, spec=spec, name=name)
        plant.SetDefaultFloatingBaseBodyPose(body, obj.X_WO)
        bodies.append(body)
    return bodies


def PalmPoseToBasePositions(plant: MultibodyPlant, X_WH: RigidTransform) -> np.ndarray:
    """Floating-base joint positions (x, y, z, roll, pitch, yaw) that put the palm at X_WH.

    The base frame differs from the palm frame by a fixed rotation set in the model
    directives; it is read from the plant (wrist at zero), not assumed.
    """
    context = plant.CreateDefaultContext()
    hand = plant.GetModelInstanceByName(HAND_INSTANCE)
    for name in WRIST_JOINTS:
        plant.GetJointByName(name, hand).set_angle(context, 0.0)
    X_BH = plant.CalcRelativeTransform(context, plant.GetFrameByName("base_link"),
                                       plant.GetFrameByName(PALM_LINK, hand))
    X_WB = X_WH @ X_BH.inverse()
    rpy = RollPitchYaw(X_WB.rotation())
    return np.concatenate([X_WB.translation(), rpy.vector()])


def SetPalmPose(plant: MultibodyPlant, context: Context, X_WH: RigidTransform) -> None:
    """Sets the floating base's joints in ``context`` so that the palm is at X_WH."""
    q = plant.GetPositions(context)
    base = plant.GetModelInstanceByName(BASE_INSTANCE)
    for name, value in zip(BASE_JOINTS, PalmPoseToBasePositions(plant, X_WH)):
        q[plant.GetJointByName(name, base).position_start()] = value
    plant.SetPositions(context, q)


def RequireFiniteState(x: np.ndarray, time_s: float) -> np.ndarray:
    """``x``, checked before a system copies it into a plant context.

    Drake's ``SetPositionsAndVelocities`` aborts the whole process on a non-finite state,
    which a simulation whose contact forces blew up produces; this raises instead, so that
    a batch of simulations loses one result, not every one.

    Raises:
        SimulationDivergedError: ``x`` has a NaN or an infinite entry.
    """
    if not np.all(np.isfinite(x)):
        raise SimulationDivergedError(f"the simulation diverged at t = {time_s:.3f} s: the "
                                      f"plant state has non-finite entries")
    return x


class GravityFeedforward(LeafSystem):
    """Outputs the actuation that cancels gravity on every actuated joint.

    Drake adds this feed-forward to each PD-controlled actuator's PD term. Grasped objects
    are separate bodies, so their weight is left to the controllers.
    """

    def __init__(self, plant: MultibodyPlant):
        super().__init__()
        self._plant = plant
        self._plant_context = plant.CreateDefaultContext()
        self._B = plant.MakeActuationMatrix()
        self.DeclareVectorInputPort("state", plant.num_multibody_states())
        self.DeclareVectorOutputPort("actuation", plant.num_actuators(), self._CalcActuation)

    def _CalcActuation(self, context: Context, output: BasicVector) -> None:
        x = RequireFiniteState(self.get_input_port(0).Eval(context), context.get_time())
        self._plant.SetPositionsAndVelocities(self._plant_context, x)
        tau_g = self._plant.CalcGravityGeneralizedForces(self._plant_context)
        output.SetFromVector(-self._B.T @ tau_g)


def ServoLagTimes(plant: MultibodyPlant, instance) -> np.ndarray:
    """How far behind a moving command each of ``instance``'s PD servos runs [s].

    A servo u = kp (q_d - q) + kd (v_d - v) that moves its joint at the commanded speed v_d
    must also push against the joint's damping b v_d, and the joints coupled to it (the
    hand's distal J0 follows J1 through a coupler constraint, ratio r, so its damping loads
    J1 by r^2 b_J0). The PD term supplies that force only from a position error, so the
    joint trails its command by (b + r^2 b_J0) / kp seconds of travel. The hand's finger
    servos (kp 1 N m/rad, J1 loaded by 0.2 N m s/rad) trail by 0.1-0.2 s: 6 deg at a
    closing leg's 30 deg/s. The arm's stiff servos trail by under a millisecond.

    Returns:
        One lag per actuator of ``instance``, in ``plant.GetJointActuatorIndices(instance)``
        order [s]. The couplings are the hand URDF's ``<mimic>`` joints, the only
        model with any.
    """
    followers: dict[str, list[tuple[str, float]]] = {}
    if plant.GetModelInstanceName(instance) == HAND_INSTANCE:
        for joint in LoadUrdf(HAND_URDF).joints:
            if joint.mimic is not None:
                followers.setdefault(joint.mimic[0], []).append((joint.name, joint.mimic[1]))
    lags = []
    for index in plant.GetJointActuatorIndices(instance):
        actuator = plant.get_joint_actuator(index)
        joint = actuator.joint()
        damping = joint.default_damping() + sum(
            ratio ** 2 * plant.GetJointByName(name, instance).default_damping()
            for name, ratio in followers.get(joint.name(), []))
        lags.append(damping / actuator.get_controller_gains().p)
    return np.array(lags)


def _SetDefaults(plant: MultibodyPlant, scenario: Scenario, hand_model_instance) -> None:
    if scenario.finger_positions is not None:
        fingers = FingerJointNames()
        if len(scenario.finger_positions) != len(fingers):
            raise ScenarioError(f"finger_positions needs {len(fingers)} values "
                                f"({', '.join(fingers)}), got {len(scenario.finger_positions)}")
        for name, value in zip(fingers, scenario.finger_positions):
            plant.GetJointByName(name, hand_model_instance).set_default_angle(value)
    if scenario.hand == "floating":
        base = plant.GetModelInstanceByName(BASE_INSTANCE)
        for name, value in zip(BASE_JOINTS, PalmPoseToBasePositions(plant, scenario.X_WH)):
            plant.GetJointByName(name, base).set_default_positions([value])
    else:
        arm = plant.GetModelInstanceByName(ARM_INSTANCE)
        if len(scenario.arm_positions) != plant.num_positions(arm):
            raise ScenarioError(f"arm_positions needs {plant.num_positions(arm)} values")
        plant.SetDefaultPositions(arm, scenario.arm_positions)


def MakeStation(scenario: Scenario, *, meshcat: Meshcat | None = None) -> Diagram:
    """Builds the station Diagram described by ``scenario``.

    Args:
        scenario: the configuration.
        meshcat: when given, a MeshcatVisualizer draws the illustration geometry.

    Returns:
        The Diagram, named "station", with the subsystems "plant" and "scene_graph" and the
        ports listed in the module docstring.
    """
    config = scenario.plant_config
    if config.discrete_contact_approximation != "sap" or config.time_step <= 0:
        # Coupler constraints (the J0 = J1 coupling) need a discrete SAP plant.
        raise ScenarioError("the station needs a discrete plant (time_step > 0) with "
                            "discrete_contact_approximation: sap")
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(config, builder)
    AddRobot(plant, hand=scenario.hand)
    AddSceneObjects(plant, scene=scenario.scene)
    hand = plant.GetModelInstanceByName(HAND_INSTANCE)
    # Both variants hold the wrist with the same servo: on the arm the URDF's own gain (5)
    # let the squeeze's reaction turn the palm, which pushed the objects out of the grasp
    # (the transfer benchmark's funnel, benchmarks/RESULTS.md).
    for name in WRIST_JOINTS:
        # Actuators carry their joint's name (the URDF transmissions say so).
        plant.GetJointActuatorByName(name, hand).set_controller_gains(
            PdControllerGains(p=scenario.wrist_kp, d=scenario.wrist_kd))
    plant.Finalize()
    _SetDefaults(plant, scenario, hand)

    gravity = builder.AddNamedSystem("gravity_feedforward", GravityFeedforward(plant))
    builder.Connect(plant.get_state_output_port(), gravity.get_input_port(0))
    builder.Connect(gravity.get_output_port(0), plant.get_actuation_input_port())

    driven = BASE_INSTANCE if scenario.hand == "floating" else ARM_INSTANCE
    builder.ExportInput(plant.get_desired_state_input_port(hand), "hand.desired_state")
    builder.ExportInput(plant.get_desired_state_input_port(plant.GetModelInstanceByName(driven)),
                        "base.desired_state" if scenario.hand == "floating"
                        else "arm.desired_state")
    builder.ExportOutput(plant.get_state_output_port(), "state")
    builder.ExportOutput(plant.get_state_output_port(hand), "hand.state")
    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
    builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    diagram = builder.Build()
    diagram.set_name("station")
    return diagram


def ActuatedPositions(plant: MultibodyPlant, context: Context, instance) -> np.ndarray:
    """The positions of ``instance``'s actuated joints in actuator order (desired-state order)."""
    q = plant.GetPositions(context)
    return np.array([q[plant.get_joint_actuator(i).joint().position_start()]
                     for i in plant.GetJointActuatorIndices(instance)])


def FixDesiredStatesToDefaults(station: Diagram, context: Context) -> None:
    """Fixes every exported desired-state port to the plant's default positions, zero velocity."""
    plant = station.GetSubsystemByName("plant")
    defaults = plant.CreateDefaultContext()
    for port_name in ("hand.desired_state", "base.desired_state", "arm.desired_state"):
        if not station.HasInputPort(port_name):
            continue
        instance = plant.GetModelInstanceByName(
            {"hand.desired_state": HAND_INSTANCE, "base.desired_state": BASE_INSTANCE,
             "arm.desired_state": ARM_INSTANCE}[port_name])
        q_d = ActuatedPositions(plant, defaults, instance)
        station.GetInputPort(port_name).FixValue(context, np.concatenate([q_d, 0 * q_d]))
