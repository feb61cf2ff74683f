"""The real cell's driver joints: their names, how they map onto the model's, and their limits.

An exported trajectory (``mgdrake.planning.joint_trajectory``) names the joints the way the
UR10e's and the Shadow Hand's drivers take them: the arm's six joints, then the hand's 20
actuated joints with the Shadow driver's names, in which J1 is the distal joint and the
coupled distal pair (our ``J0`` following ``J1``, URDF ``<mimic>``) is one joint ``J0``
whose value is the sum of the two. ``driver_joints.yaml`` (beside this file) holds the
mapping, the limits the export is checked against and where they come from;
``docs/TRAJECTORY_FORMAT.md`` documents them for users.

``DriverJoints(plant)`` turns the station's desired-state vectors (``arm.desired_state``
and ``hand.desired_state``, actuator order) and a planning plant's configurations into
driver-joint vectors, and back.
"""

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import numpy as np
from pydrake.all import DiscreteContactApproximation, MultibodyPlant
from pydrake.common.yaml import yaml_load_typed

from mgdrake.errors import MgdrakeError, ModelError
from mgdrake.robot import ARM_INSTANCE, HAND_INSTANCE, HAND_URDF, AddRobot
from mgdrake.typed_yaml import YAML_ERRORS

DRIVER_JOINTS_FILE = Path(__file__).with_name("driver_joints.yaml")


class JointLimitError(MgdrakeError, ValueError):
    """A trajectory point exceeds a driver joint's published limit."""


@dataclass
class DriverJoint:
    """One joint as a driver takes it.

    Attributes:
        name: the driver's name for it.
        model_joints: the model's joints it moves: the actuated one first, then those
            coupled to it (their sum is the driver joint's value).
        lower, upper: its position range [rad].
        max_velocity: its largest speed [rad/s] (None: not checked).
        max_acceleration: its largest acceleration [rad/s^2] (None: not checked).
    """

    name: str = ""
    model_joints: list[str] = field(default_factory=list)
    lower: float = 0.0
    upper: float = 0.0
    max_velocity: float | None = None
    max_acceleration: float | None = None


@dataclass
class DriverJointsConfig:
    """The driver joints of both robots, in export order, and the sources of their limits.

    Attributes:
        arm: the UR10e's six joints.
        hand: the Shadow Hand's 20 actuated joints.
        sources: per robot, where its names and limits come from.
    """

    arm: list[DriverJoint] = field(default_factory=list)
    hand: list[DriverJoint] = field(default_factory=list)
    sources: dict[str, str] = field(default_factory=dict)

    @property
    def joints(self) -> list[DriverJoint]:
        """The arm's joints, then the hand's."""
        return [*self.arm, *self.hand]


@cache
def LoadDriverJointsConfig(filename: Path = DRIVER_JOINTS_FILE) -> DriverJointsConfig:
    """The driver joints file (default: the package's ``driver_joints.yaml``).

    Raises:
        ModelError: the file is missing or does not match ``DriverJointsConfig``.
    """
    try:
        return yaml_load_typed(schema=DriverJointsConfig, filename=str(filename))
    except (OSError, *YAML_ERRORS) as e:
        raise ModelError(f"driver joints file {filename}: {e}") from e


@cache
def _MimicMultipliers() -> dict[str, tuple[str, float]]:
    """follower joint -> (leader joint, multiplier), from the hand URDF's ``<mimic>``."""
    mimics = {}
    for joint in ET.parse(HAND_URDF).getroot().findall("joint"):
        mimic = joint.find("mimic")
        if mimic is not None:
            mimics[joint.get("name")] = (mimic.get("joint"),
                                         float(mimic.get("multiplier", 1.0)))
    return mimics


class DriverJoints:
    """Maps the station's commands and a planning plant's positions to driver joints.

    Args:
        plant: a finalized plant with the UR10e and the hand (the station's, or any plant
            built with ``AddRobot(hand="arm")``): its actuator order is that of the
            station's ``arm.desired_state`` and ``hand.desired_state`` ports.
        config: the driver joints (default: the package's file).

    Raises:
        ModelError: the file's joints do not cover the plant's actuators one to one, or a
            coupled joint does not follow its actuated joint.
    """

    def __init__(self, plant: MultibodyPlant, config: DriverJointsConfig | None = None):
        self.config = config or LoadDriverJointsConfig()
        mimics = _MimicMultipliers()
        self.names = [j.name for j in self.config.joints]
        self.num_arm = len(self.config.arm)
        self._actuated = {}  # robot -> actuator joint names, in port order
        self._rows, self._gains = {}, {}
        for robot, instance, joints in (("arm", ARM_INSTANCE, self.config.arm),
                                        ("hand", HAND_INSTANCE, self.config.hand)):
            model = plant.GetModelInstanceByName(instance)
            actuated = [plant.get_joint_actuator(i).joint().name()
                        for i in plant.GetJointActuatorIndices(model)]
            leaders = [j.model_joints[0] if j.model_joints else "" for j in joints]
            if sorted(leaders) != sorted(actuated):
                raise ModelError(f"the driver joints of the {robot} drive {sorted(leaders)}, "
                                 f"but the model actuates {sorted(actuated)}")
            gains = []
            for joint in joints:
                leader, gain = joint.model_joints[0], 1.0
                for follower in joint.model_joints[1:]:
                    if mimics.get(follower, ("", 0.0))[0] != leader:
                        raise ModelError(f"driver joint {joint.name}: {follower} does not "
                                         f"follow {leader} in {HAND_URDF.name}")
                    gain += mimics[follower][1]
                gains.append(gain)
            self._actuated[robot] = actuated
            self._rows[robot] = np.array([actuated.index(leader) for leader in leaders])
            self._gains[robot] = np.array(gains)

    @property
    def arm_names(self) -> list[str]:
        return self.names[:self.num_arm]

    @property
    def hand_names(self) -> list[str]:
        return self.names[self.num_arm:]

    def HandActuatorNames(self) -> list[str]:
        """The hand's actuated joints (the model's names), in ``hand.desired_state`` order."""
        return list(self._actuated["hand"])

    def FromActuators(self, arm: np.ndarray, hand: np.ndarray) -> np.ndarray:
        """Driver-joint values from actuator-order values (positions or velocities).

        Args:
            arm: (..., 6) the arm's actuated joints.
            hand: (..., 20) the hand's actuated joints.

        Returns:
            (..., 26) in ``names`` order.
        """
        return np.concatenate([np.asarray(arm)[..., self._rows["arm"]] * self._gains["arm"],
                               np.asarray(hand)[..., self._rows["hand"]] * self._gains["hand"]],
                              axis=-1)

    def ToActuators(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The inverse of ``FromActuators``: (arm (..., 6), hand (..., 20)) in actuator order."""
        values = np.asarray(values, dtype=float)
        out = []
        for robot, part in (("arm", values[..., :self.num_arm]),
                            ("hand", values[..., self.num_arm:])):
            actuators = np.zeros(part.shape[:-1] + (len(self._actuated[robot]),))
            actuators[..., self._rows[robot]] = part / self._gains[robot]
            out.append(actuators)
        return out[0], out[1]

    def FromPlant(self, plant: MultibodyPlant, q: np.ndarray) -> np.ndarray:
        """Driver-joint values from configurations (or velocities), (..., nq), of a plant
        with the robot's joints (e.g. the planning plant), matched by joint name."""
        q = np.asarray(q)
        return self.FromActuators(*(
            q[..., [plant.GetJointByName(name).position_start() for name in names]]
            for names in (self._actuated["arm"], self._actuated["hand"])))

    def ToPlant(self, plant: MultibodyPlant, values: np.ndarray,
                q: np.ndarray) -> np.ndarray:
        """``q`` (a configuration of ``plant``) with the robot's joints set from driver-joint
        values, the coupled joints included (each follower at its multiplier)."""
        q = np.array(q, dtype=float)
        mimics = _MimicMultipliers()
        arm, hand = self.ToActuators(values)
        for names, part in ((self._actuated["arm"], arm), (self._actuated["hand"], hand)):
            for name, value in zip(names, part):
                q[plant.GetJointByName(name).position_start()] = value
        for follower, (leader, multiplier) in mimics.items():
            if plant.HasJointNamed(follower):
                q[plant.GetJointByName(follower).position_start()] = (
                    multiplier * q[plant.GetJointByName(leader).position_start()])
        return q


@cache
def RobotPlant() -> MultibodyPlant:
    """A finalized plant with the table, the UR10e and the hand only (the station's joints
    and actuators in the station's order, without its objects); shared, do not modify."""
    plant = MultibodyPlant(time_step=0.01)
    # The hand's <mimic> couplers need a SAP plant (as in mgdrake.station).
    plant.set_discrete_contact_approximation(DiscreteContactApproximation.kSap)
    AddRobot(plant, hand="arm")
    plant.Finalize()
    return plant


@cache
def DefaultDriverJoints() -> DriverJoints:
    """``DriverJoints`` of the package's file on ``RobotPlant()``."""
    return DriverJoints(RobotPlant())
