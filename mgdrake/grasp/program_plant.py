"""The kinematic plant of the pre-grasp program: the floating hand with the scene welded.

The pre-grasp program (``mgdrake.grasp.program``) optimises over this plant's 30 positions:
the floating base's 6 joints (x, y, z, yaw, pitch, roll: the palm pose up to a fixed
rotation), the 2 wrist joints (held at zero) and the 22 finger joints. Each scene object is
welded at its pose, so its convex collision pieces are fixed geometry that Drake's signed
distance queries see exactly; the table is there too. The plant is continuous-time
(kinematics and signed distance only). Its ``<mimic>`` coupler constraints are not used by
a MathematicalProgram: the program imposes J0 = J1 as a linear equality.

``PointKinematics`` and ``LinkPoseKinematics`` map the plant positions (float or
``AutoDiffXd``) to world positions of points fixed on hand links, or to the links' poses,
with the Jacobian from Drake, so torch functions of points or link poses compose with
Drake's kinematics through ``torch_drake.TorchFunction``.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.all import (
    AddMultibodyPlant,
    Context,
    Diagram,
    DiagramBuilder,
    JacobianWrtVariable,
    MultibodyPlant,
    MultibodyPlantConfig,
    RigidTransform,
)

from mgdrake.grasp.torch_drake import EvaluateWithJacobian
from mgdrake.objects import AddObject
from mgdrake.robot import (
    BASE_INSTANCE,
    BASE_JOINTS,
    HAND_INSTANCE,
    PALM_LINK,
    WRIST_JOINTS,
    AddRobot,
)
from mgdrake.scene import TabletopScene
from mgdrake.station import PalmPoseToBasePositions


@dataclass
class HandPlant:
    """The plant, its diagram and context, and where the hand's joints sit in its positions.

    Attributes:
        diagram: the diagram holding the plant and its SceneGraph.
        plant: the finalized plant.
        diagram_context: a context of the diagram (the program evaluates in it).
        context: the plant's context inside ``diagram_context``.
        base_indices: position indices of the 6 base joints, in ``BASE_JOINTS`` order.
        wrist_indices: position indices of the wrist joints.
        finger_indices: position indices of the finger joints, in ``finger_joints`` order.
    """

    diagram: Diagram
    plant: MultibodyPlant
    diagram_context: Context
    context: Context
    base_indices: np.ndarray
    wrist_indices: np.ndarray
    finger_indices: np.ndarray

    def Positions(self, X_WH: RigidTransform, q: Sequence[float]) -> np.ndarray:
        """The plant positions of a palm pose and 22 finger joints (wrist at zero)."""
        x = np.zeros(self.plant.num_positions())
        x[self.base_indices] = PalmPoseToBasePositions(self.plant, X_WH)
        x[self.finger_indices] = np.asarray(q, float)
        return x

    def PalmPose(self, x: np.ndarray) -> RigidTransform:
        """X_WH of the plant positions x."""
        SetPositionsIfChanged(self.plant, self.context, x)
        hand = self.plant.GetModelInstanceByName(HAND_INSTANCE)
        return self.plant.EvalBodyPoseInWorld(self.context,
                                              self.plant.GetBodyByName(PALM_LINK, hand))

    def Body(self, link: str):
        """The hand body of a URDF link."""
        return self.plant.GetBodyByName(link, self.plant.GetModelInstanceByName(HAND_INSTANCE))


def MakeHandPlant(scene: TabletopScene, finger_joints: Sequence[str]) -> HandPlant:
    """Builds the floating hand, the table and the scene's objects welded at X_WO.

    Args:
        scene: the objects and their poses.
        finger_joints: the 22 finger joint names (``HandModel.finger_joints``).
    """
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.0), builder)
    AddRobot(plant, hand="floating")
    for obj, spec, name in zip(scene.objects, scene.Specs(), scene.InstanceNames()):
        body = AddObject(plant, spec=spec, name=name)
        plant.WeldFrames(plant.world_frame(), body.body_frame(), obj.X_WO)
    plant.Finalize()
    diagram = builder.Build()
    diagram_context = diagram.CreateDefaultContext()
    base = plant.GetModelInstanceByName(BASE_INSTANCE)
    hand = plant.GetModelInstanceByName(HAND_INSTANCE)

    def Indices(names, instance):
        return np.array([plant.GetJointByName(n, instance).position_start() for n in names])

    return HandPlant(diagram=diagram, plant=plant, diagram_context=diagram_context,
                     context=plant.GetMyMutableContextFromRoot(diagram_context),
                     base_indices=Indices(BASE_JOINTS, base),
                     wrist_indices=Indices(WRIST_JOINTS, hand),
                     finger_indices=Indices(finger_joints, hand))


def SetPositionsIfChanged(plant: MultibodyPlant, context: Context, x: np.ndarray) -> None:
    """Sets the positions unless they are already set (keeps the kinematics cache)."""
    if not np.array_equal(plant.GetPositions(context), x):
        plant.SetPositions(context, x)


class PointKinematics:
    """World positions of points fixed on hand links, as a function of the plant positions.

    Args:
        hand_plant: the plant.
        links: the link of each point.
        p_L: (N, 3) the points in their link frames [m].
    """

    def __init__(self, hand_plant: HandPlant, links: Sequence[str], p_L: np.ndarray):
        self.plant = hand_plant.plant
        self.context = hand_plant.context
        self.hand_plant = hand_plant
        self.SetPoints(links, p_L)

    def SetPoints(self, links: Sequence[str], p_L: np.ndarray) -> None:
        """Replaces the points (e.g. contacts moved to where their links touch)."""
        p_L = np.asarray(p_L, float).reshape(-1, 3)
        if len(links) != len(p_L):
            raise ValueError(f"{len(links)} links for {len(p_L)} points")
        self.links = list(links)
        self.p_L = p_L.copy()
        self.num_points = len(p_L)
        self._last = None
        self._groups = []
        for link in dict.fromkeys(links):
            rows = np.array([i for i, l in enumerate(links) if l == link])
            self._groups.append((self.hand_plant.Body(link).body_frame(), rows,
                                 p_L[rows].T.copy()))

    def Value(self, x: np.ndarray) -> np.ndarray:
        """(N, 3) the points in the world at plant positions x."""
        SetPositionsIfChanged(self.plant, self.context, x)
        p_W = np.zeros((self.num_points, 3))
        world = self.plant.world_frame()
        for frame, rows, p_B in self._groups:
            p_W[rows] = self.plant.CalcPointsPositions(self.context, frame, p_B, world).T
        return p_W

    def ValueAndJacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) world points and their (3N, nq) Jacobian (rows x0, y0, z0, x1, ...)."""
        if self._last is not None and np.array_equal(self._last[0], x):
            return self._last[1], self._last[2]  # costs and constraints share an iterate
        p_W = self.Value(x)
        J = np.zeros((3 * self.num_points, len(x)))
        world = self.plant.world_frame()
        for frame, rows, p_B in self._groups:
            Jg = self.plant.CalcJacobianTranslationalVelocity(
                self.context, JacobianWrtVariable.kQDot, frame, p_B, world, world)
            index = (3 * rows[:, None] + np.arange(3)[None]).reshape(-1)
            J[index] = Jg
        self._last = (np.array(x, float), p_W, J)
        return p_W, J

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """(3N,) flattened world points; ``AutoDiffXd`` when x is ``AutoDiffXd``."""
        return EvaluateWithJacobian(x, value=lambda v: self.Value(v).reshape(-1),
                                    value_and_jacobian=lambda v: self.ValueAndJacobian(v))


class LinkPoseKinematics:
    """World poses of hand links, flattened, as a function of the plant positions.

    The output is ``[vec(R_WL_0), ..., vec(R_WL_n), p_WL_0, ..., p_WL_n]`` (rotations row
    major), so torch functions of link poses (``HandModel.TransformPoints``,
    ``energy.RolledContacts``) can run on Drake's kinematics. The derivative of a rotation
    with respect to q_i is ``[w_i]x R``, with ``w_i`` the i-th column of the link's angular
    velocity Jacobian.

    Args:
        hand_plant: the plant.
        links: the link names, in the order the torch side expects (``HandModel.link_names``).
    """

    def __init__(self, hand_plant: HandPlant, links: Sequence[str]):
        self.plant = hand_plant.plant
        self.context = hand_plant.context
        self.frames = [hand_plant.Body(l).body_frame() for l in links]
        self._last = None

    def Value(self, x: np.ndarray) -> np.ndarray:
        """(12 L,) the flattened link poses at plant positions x."""
        SetPositionsIfChanged(self.plant, self.context, x)
        poses = [f.CalcPoseInWorld(self.context) for f in self.frames]
        return np.concatenate([np.stack([X.rotation().matrix() for X in poses]).reshape(-1),
                               np.stack([X.translation() for X in poses]).reshape(-1)])

    def ValueAndJacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The flattened poses and their (12 L, nq) Jacobian."""
        if self._last is not None and np.array_equal(self._last[0], x):
            return self._last[1], self._last[2]
        value = self.Value(x)
        L, nq = len(self.frames), len(x)
        R = value[:9 * L].reshape(L, 3, 3)
        world = self.plant.world_frame()
        J_R, J_p = np.zeros((L, 3, 3, nq)), np.zeros((L, 3, nq))
        for k, frame in enumerate(self.frames):
            J = self.plant.CalcJacobianSpatialVelocity(
                self.context, JacobianWrtVariable.kQDot, frame, np.zeros(3), world, world)
            w = J[:3]  # (3, nq) angular
            skew = np.zeros((nq, 3, 3))
            skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -w[2], w[1], -w[0]
            skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = w[2], -w[1], w[0]
            J_R[k] = np.einsum("nij,jk->ikn", skew, R[k])
            J_p[k] = J[3:]
        jacobian = np.concatenate([J_R.reshape(9 * L, nq), J_p.reshape(3 * L, nq)])
        self._last = (np.array(x, float), value, jacobian)
        return value, jacobian

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """The flattened poses; ``AutoDiffXd`` when x is ``AutoDiffXd``."""
        return EvaluateWithJacobian(x, value=self.Value, value_and_jacobian=self.ValueAndJacobian)


__all__ = ["HandPlant", "LinkPoseKinematics", "MakeHandPlant", "PointKinematics",
           "SetPositionsIfChanged"]
