"""The floating base's six joints, emulated by the UR10e: one action space for both stations.

A lifting policy commands the hand's carrier with six entries. On the floating station they
are the base's joints, in its actuator order ``FLOATING_DRIVEN`` (x, y, z: world-aligned
prismatic joints; yaw, pitch, roll: revolute joints, so the base link's orientation is
``RollPitchYaw(roll, pitch, yaw)``). On the arm station, ``ArmBaseEmulation`` gives the same
entries the same meaning: the pose of the frame B that the floating base's ``base_link``
would be (fixed on the hand's forearm by the floating model's weld, read from the model
directives), so a policy trained on the floating hand moves the hand the same way on the
arm. Its methods turn base coordinates into UR10e joint targets by damped least-squares
differential inverse kinematics of B, and base rates into joint velocities.
"""

import numpy as np
from pydrake.all import (
    JacobianWrtVariable,
    MultibodyPlant,
    RigidTransform,
    RollPitchYaw,
)

from mgdrake.errors import MgdrakeError
from mgdrake.robot import ARM_INSTANCE, HAND_INSTANCE, AddRobot

FLOATING_DRIVEN = ("base_x", "base_y", "base_z", "base_yaw", "base_pitch", "base_roll")


def ForearmInBase() -> RigidTransform:
    """X_BF: the hand's forearm in the floating base's ``base_link`` frame (from the model)."""
    plant = MultibodyPlant(0.0)
    AddRobot(plant, hand="floating")
    plant.Finalize()
    context = plant.CreateDefaultContext()
    return plant.CalcRelativeTransform(context, plant.GetFrameByName("base_link"),
                                       plant.GetFrameByName("forearm",
                                                            plant.GetModelInstanceByName(
                                                                HAND_INSTANCE)))


def BaseCoordinates(X_WB: RigidTransform) -> np.ndarray:
    """(x, y, z, yaw, pitch, roll) of a base pose, in ``FLOATING_DRIVEN`` order."""
    roll, pitch, yaw = RollPitchYaw(X_WB.rotation()).vector()
    return np.concatenate([X_WB.translation(), [yaw, pitch, roll]])


def BasePose(coordinates: np.ndarray) -> RigidTransform:
    """The inverse of ``BaseCoordinates``."""
    x, y, z, yaw, pitch, roll = np.asarray(coordinates, float)
    return RigidTransform(RollPitchYaw(roll, pitch, yaw), [x, y, z])


class ArmBaseEmulation:
    """Maps floating-base coordinates and rates to UR10e joint targets and velocities.

    Args:
        plant: the arm-variant station plant (finalized).
        q_start: the plant's full position vector (the non-arm entries are kept fixed in the
            kinematics; the hand's wrist joints move B relative to the palm, not to the arm).
        damping: damped least-squares regularisation.
        iterations: Newton steps per ``ArmTargets`` call (targets move a few millimetres per
            control period, so one or two suffice).
    """

    def __init__(self, plant: MultibodyPlant, q_start: np.ndarray, *, damping: float = 1e-4,
                 iterations: int = 2):
        if not plant.HasModelInstanceNamed(ARM_INSTANCE):
            raise MgdrakeError("ArmBaseEmulation needs the arm-variant station plant")
        self._plant = plant
        self._context = plant.CreateDefaultContext()
        self._q = np.asarray(q_start, float).copy()
        arm = plant.GetModelInstanceByName(ARM_INSTANCE)
        joints = [plant.get_joint_actuator(i).joint() for i in plant.GetJointActuatorIndices(arm)]
        self._arm_q = [j.position_start() for j in joints]
        self._arm_v = [j.velocity_start() for j in joints]
        # An index, not the frame (see ``mgdrake.lifting.contacts.HandActuation.actuators``).
        self._forearm_index = plant.GetFrameByName(
            "forearm", plant.GetModelInstanceByName(HAND_INSTANCE)).index()
        self._X_FB = ForearmInBase().inverse()
        self._damping, self._iterations = damping, iterations

    @property
    def _forearm(self):
        return self._plant.get_frame(self._forearm_index)

    def _Set(self, q_arm: np.ndarray) -> None:
        self._q[self._arm_q] = q_arm
        self._plant.SetPositions(self._context, self._q)

    def BasePoseAt(self, q_arm: np.ndarray) -> RigidTransform:
        """X_WB with the arm at ``q_arm``."""
        self._Set(q_arm)
        return self._plant.CalcRelativeTransform(self._context, self._plant.world_frame(),
                                                 self._forearm) @ self._X_FB

    def _Jacobian(self) -> np.ndarray:
        return self._plant.CalcJacobianSpatialVelocity(
            self._context, JacobianWrtVariable.kV, self._forearm, self._X_FB.translation(),
            self._plant.world_frame(), self._plant.world_frame())[:, self._arm_v]

    def _Solve(self, J: np.ndarray, V: np.ndarray) -> np.ndarray:
        return J.T @ np.linalg.solve(J @ J.T + self._damping * np.eye(6), V)

    def ArmTargets(self, q_arm: np.ndarray, X_WBd: RigidTransform) -> np.ndarray:
        """Arm joints, from ``q_arm``, that put B at ``X_WBd`` (damped least squares)."""
        q = np.asarray(q_arm, float).copy()
        for _ in range(self._iterations):
            X_WB = self.BasePoseAt(q)
            R_error = (X_WBd.rotation() @ X_WB.rotation().inverse()).ToAngleAxis()
            error = np.concatenate([R_error.angle() * R_error.axis(),
                                    X_WBd.translation() - X_WB.translation()])
            q = q + self._Solve(self._Jacobian(), error)
        return q

    def ArmVelocities(self, q_arm: np.ndarray, rates: np.ndarray) -> np.ndarray:
        """Arm joint velocities that move B at ``rates`` (``FLOATING_DRIVEN`` order)."""
        rates = np.asarray(rates, float)
        rpy = RollPitchYaw(self.BasePoseAt(q_arm).rotation())
        w_WB = rpy.CalcAngularVelocityInParentFromRpyDt(rates[[5, 4, 3]])
        return self._Solve(self._Jacobian(), np.concatenate([w_WB, rates[:3]]))
