"""The lifting policy's observation (paper Table I(a)), teacher and student variants.

Layout of the flat vector, in this order (``ObservationLayout`` gives names and sizes):

| name | size | meaning |
|---|---|---|
| joint_positions | 22 | hand finger joints q (``HandModel.finger_joints`` order) [rad] |
| joint_velocities | 22 | their velocities [rad/s] |
| joint_torques | 22 | actuator torques of the PD law, clamped to the effort limits, on each joint (0 on coupled distal joints, which have no actuator) [N m] |
| fingertip_wrenches | 5 x 6 | net contact force then torque (about the link origin) on ff/mf/rf/lf/th distal links, palm frame [N, N m] |
| base_state | 12 | palm position, XYZ Euler angles, linear and angular velocity, world frame |
| last_action | 24 | the controller's last command: 18 actuated finger targets, 6 base (or arm) targets |
| joint_goals | 22 | the pre-grasp's finger joints [rad] |
| joint_residues | 22 | joint_positions - joint_goals [rad] |
| orientation_goal | 3 | the pre-grasp palm orientation, XYZ Euler [rad] |
| orientation_residue | 3 | rotation from the goal to the current palm orientation, as a rotation vector [rad] |
| object_{i}_state | 12 | teacher only: object i's position, XYZ Euler, linear and angular velocity, palm frame |
| object_{i}_goal | 6 | teacher only: object i's pre-grasp pose in the palm frame (position, XYZ Euler) |
| object_{i}_residue | 6 | teacher only: current minus goal (position; rotation vector) |

The paper's point-cloud features (hand, each object for the teacher, the scene for the
student, 256 each) come from a PointNet that the policy owns; the observation carries the
raw clouds beside the vector instead: ``points`` holds the scene cloud (student: from
``PointCloudFusion``) expressed in the palm frame. Everything geometric is in the palm frame
as in the paper, except the base state, which is the palm's own state in the world.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.all import (
    ContactResults,
    Context,
    MultibodyPlant,
    RigidTransform,
    RollPitchYaw,
    RotationMatrix,
)

from mgdrake.errors import MgdrakeError
from mgdrake.lifting.contacts import CachedHandModel, HandActuation
from mgdrake.robot import HAND_INSTANCE

FINGERTIPS = ("ffdistal", "mfdistal", "rfdistal", "lfdistal", "thdistal")
VARIANTS = ("teacher", "student")


class ObservationError(MgdrakeError, ValueError):
    """An observation request is invalid (unknown variant, wrong sizes)."""


def ObservationLayout(variant: str, num_objects: int) -> list[tuple[str, int]]:
    """(name, size) of each entry of the flat observation, in order."""
    if variant not in VARIANTS:
        raise ObservationError(f"unknown observation variant '{variant}': choose teacher or "
                               f"student")
    layout = [("joint_positions", 22), ("joint_velocities", 22), ("joint_torques", 22),
              ("fingertip_wrenches", 30), ("base_state", 12), ("last_action", 24),
              ("joint_goals", 22), ("joint_residues", 22), ("orientation_goal", 3),
              ("orientation_residue", 3)]
    if variant == "teacher":
        for i in range(num_objects):
            layout += [(f"object_{i}_state", 12), (f"object_{i}_goal", 6),
                       (f"object_{i}_residue", 6)]
    return layout


@dataclass
class ObservationGoals:
    """The goals of an episode, from its pre-grasp.

    Attributes:
        joint_positions: the 22 pre-grasp finger joints [rad].
        R_WH: the pre-grasp palm orientation.
        X_HO: each object's pose in the palm frame at the pre-grasp.
    """

    joint_positions: np.ndarray
    R_WH: RotationMatrix
    X_HO: list[RigidTransform]

    @staticmethod
    def FromPreGrasp(pregrasp) -> "ObservationGoals":
        X_HW = pregrasp.X_WH.inverse()
        return ObservationGoals(pregrasp.finger_positions, pregrasp.X_WH.rotation(),
                                [X_HW @ X_WO for X_WO in pregrasp.object_poses])


def _RotationVector(R: RotationMatrix) -> np.ndarray:
    angle_axis = R.ToAngleAxis()
    return angle_axis.angle() * angle_axis.axis()


def _Pose6(X: RigidTransform) -> np.ndarray:
    return np.concatenate([X.translation(), RollPitchYaw(X.rotation()).vector()])


class ObservationBuilder:
    """Computes observations from a station plant's context.

    Args:
        plant: the station plant (either variant).
        object_names: the objects' body names (scene order).
        goals: the episode's goals.
        variant: "teacher" (object states and goals) or "student" (no object information).
    """

    def __init__(self, plant: MultibodyPlant, *, object_names: list[str],
                 goals: ObservationGoals, variant: str):
        self.layout = ObservationLayout(variant, len(object_names))
        self.size = sum(size for _, size in self.layout)
        self._plant, self._goals, self._variant = plant, goals, variant
        hand = plant.GetModelInstanceByName(HAND_INSTANCE)
        # Indices, not element references (see ``HandActuation.actuators``).
        self._palm_index = plant.GetBodyByName("palm", hand).index()
        self._tip_indices = [plant.GetBodyByName(n, hand).index() for n in FINGERTIPS]
        self._object_indices = [plant.GetBodyByName(n).index() for n in object_names]
        self._actuation = HandActuation(plant)
        actuators = self._actuation.actuators
        self._actuator_q = [a.joint().position_start() for a in actuators]
        self._actuator_v = [a.joint().velocity_start() for a in actuators]
        joints = [plant.GetJointByName(n, hand) for n in CachedHandModel().finger_joints]
        self._joint_q = [j.position_start() for j in joints]  # one-dof revolute joints
        self._joint_v = [j.velocity_start() for j in joints]
        # Each finger joint's actuator column (None: a coupled follower, no actuator).
        column = {name: k for k, name in enumerate(self._actuation.joint_names)}
        self._joint_actuator = [column.get(j.name()) for j in joints]

    @property
    def _palm(self):
        return self._plant.get_body(self._palm_index)

    @property
    def _tips(self) -> list:
        return [self._plant.get_body(i) for i in self._tip_indices]

    @property
    def _objects(self) -> list:
        return [self._plant.get_body(i) for i in self._object_indices]

    def Compute(self, context: Context, *, contact_results: ContactResults,
                hand_command: np.ndarray, last_action: np.ndarray,
                scene_points_W: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The observation's entries (see the module docstring), plus ``vector`` and ``points``.

        Args:
            context: the plant's context.
            contact_results: the plant's contact results.
            hand_command: the hand's desired state [q_d (20), v_d (20)] (for the torques).
            last_action: the controller's last action (24).
            scene_points_W: (N, 3) scene cloud in the world (student), or None.
        """
        plant = self._plant
        q = plant.GetPositions(context)[self._joint_q]
        v = plant.GetVelocities(context)[self._joint_v]
        X_WH = plant.EvalBodyPoseInWorld(context, self._palm)
        V_WH = plant.EvalBodySpatialVelocityInWorld(context, self._palm)
        X_HW = X_WH.inverse()
        obs = {"joint_positions": q, "joint_velocities": v,
               "joint_torques": self._JointTorques(context, hand_command),
               "fingertip_wrenches": self._FingertipWrenches(context, contact_results, X_HW),
               "base_state": np.concatenate([_Pose6(X_WH), V_WH.translational(),
                                             V_WH.rotational()]),
               "last_action": np.asarray(last_action, float),
               "joint_goals": self._goals.joint_positions,
               "joint_residues": q - self._goals.joint_positions,
               "orientation_goal": RollPitchYaw(self._goals.R_WH).vector(),
               "orientation_residue": _RotationVector(
                   X_WH.rotation() @ self._goals.R_WH.inverse())}
        if self._variant == "teacher":
            obs.update(self.ObjectEntries(context))
        obs["vector"] = np.concatenate([np.ravel(obs[name]) for name, _ in self.layout])
        if len(obs["vector"]) != self.size:
            raise ObservationError(f"observation has {len(obs['vector'])} values, layout "
                                   f"{self.size}")
        obs["points"] = (None if scene_points_W is None
                         else X_HW.multiply(np.asarray(scene_points_W).T).T)
        return obs

    def ObjectEntries(self, context: Context) -> dict[str, np.ndarray]:
        """The teacher-only rows (``object_{i}_state``, ``_goal``, ``_residue``) of every object.

        They depend on the plant's context alone, so an expert can complete a student's
        observation with them (the student layout is the teacher layout's prefix).
        """
        plant = self._plant
        X_HW = plant.EvalBodyPoseInWorld(context, self._palm).inverse()
        R_HW = X_HW.rotation()
        entries = {}
        for i, (body, X_HO_goal) in enumerate(zip(self._objects, self._goals.X_HO)):
            X_HO = X_HW @ plant.EvalBodyPoseInWorld(context, body)
            V = plant.EvalBodySpatialVelocityInWorld(context, body)
            entries[f"object_{i}_state"] = np.concatenate([
                _Pose6(X_HO), R_HW @ V.translational(), R_HW @ V.rotational()])
            entries[f"object_{i}_goal"] = _Pose6(X_HO_goal)
            entries[f"object_{i}_residue"] = np.concatenate([
                X_HO.translation() - X_HO_goal.translation(),
                _RotationVector(X_HO.rotation() @ X_HO_goal.rotation().inverse())])
        return entries

    def _JointTorques(self, context: Context, hand_command: np.ndarray) -> np.ndarray:
        act = self._actuation
        q_all = self._plant.GetPositions(context)
        v_all = self._plant.GetVelocities(context)
        n = len(self._actuator_q)
        tau = np.clip(act.kp * (hand_command[:n] - q_all[self._actuator_q])
                      + act.kd * (hand_command[n:] - v_all[self._actuator_v]),
                      -act.effort_limits, act.effort_limits)
        return np.array([0.0 if k is None else tau[k] for k in self._joint_actuator])

    def _FingertipWrenches(self, context: Context, contact_results: ContactResults,
                           X_HW: RigidTransform) -> np.ndarray:
        tips = self._tips
        wrenches = np.zeros((len(tips), 6))
        index = {int(i): k for k, i in enumerate(self._tip_indices)}
        for i in range(contact_results.num_point_pair_contacts()):
            info = contact_results.point_pair_contact_info(i)
            f_W, p_W = info.contact_force(), info.contact_point()  # force on body B
            for body_index, sign in ((info.bodyB_index(), 1.0), (info.bodyA_index(), -1.0)):
                k = index.get(int(body_index))
                if k is None:
                    continue
                X_WL = self._plant.EvalBodyPoseInWorld(context, tips[k])
                f = sign * f_W
                wrenches[k, :3] += X_HW.rotation() @ f
                wrenches[k, 3:] += X_HW.rotation() @ np.cross(p_W - X_WL.translation(), f)
        return wrenches.reshape(-1)
