"""Contact geometry of a pre-grasp, for the lifting controllers.

A ``PreGrasp`` assigns hand contacts to each object as (link, p_L). The lifting controllers
need more: where each contact lies on its object's surface (p_O, the closest surface point,
in the object frame) and the inward surface normal there (n_O, pointing into the object).
Both are fixed in the object frame, so at run time they follow the object's pose. They also
need the contact's hand Jacobian restricted to the hand's actuators, with the coupled distal
joints (J0 = J1) folded into their leaders, which ``HandActuation`` provides.
"""

import functools
from dataclasses import dataclass

import numpy as np
import trimesh
from pydrake.all import Context, JacobianWrtVariable, MultibodyPlant, RigidTransform

from mgdrake.errors import MgdrakeError
from mgdrake.grasp.pregrasp import PreGrasp
from mgdrake.hand.hand_model import HandModel
from mgdrake.robot import HAND_INSTANCE

FINGER_PREFIXES = ("ff", "mf", "rf", "lf", "th")


@functools.lru_cache(maxsize=1)
def CachedHandModel():
    """The default ``HandModel`` (joint order and couplings), built once per process."""
    return HandModel()


class ContactError(MgdrakeError, ValueError):
    """A pre-grasp's contacts do not match the hand model (unknown link names)."""


@dataclass
class ObjectContactGeometry:
    """The contacts of one object, in the frames the controllers need.

    Attributes:
        body_name: the object's body (and model-instance) name in the plant.
        links: hand link (body) name of each contact.
        p_L: (n, 3) each contact point in its link's frame [m].
        p_O: (n, 3) the closest object-surface point to each contact, object frame [m].
        n_O: (n, 3) the inward unit surface normal at p_O, object frame.
        gap: (n,) signed distance of each contact point to the surface at the pre-grasp [m]
            (positive: off the surface; negative: penetrating).
    """

    body_name: str
    links: list[str]
    p_L: np.ndarray
    p_O: np.ndarray
    n_O: np.ndarray
    gap: np.ndarray


def _HandLinkPosesInPalm(plant: MultibodyPlant, finger_positions: np.ndarray,
                         links: set[str]) -> dict[str, RigidTransform]:
    context = plant.CreateDefaultContext()
    hand = plant.GetModelInstanceByName(HAND_INSTANCE)
    for name, value in zip(CachedHandModel().finger_joints, finger_positions):
        plant.GetJointByName(name, hand).set_angle(context, value)
    palm = plant.GetFrameByName("palm", hand)
    poses = {}
    for link in links:
        if not plant.HasBodyNamed(link, hand):
            raise ContactError(f"pre-grasp contact link '{link}' is not a body of the hand")
        poses[link] = plant.CalcRelativeTransform(context, palm,
                                                  plant.GetBodyByName(link, hand).body_frame())
    return poses


def PreGraspContactGeometry(plant: MultibodyPlant, pregrasp: PreGrasp) -> list[ObjectContactGeometry]:
    """Each object's contacts on its surface, with inward normals, from the pre-grasp.

    Args:
        plant: a finalized station plant (either variant) holding the scene's objects.
        pregrasp: the pre-grasp; its palm pose, finger joints and object poses fix where the
            contacts are relative to each object.

    Returns:
        One entry per scene object (scene order); an object without contacts has n = 0.
    """
    links = {link for c in pregrasp.contacts for link in c.links}
    X_HL = _HandLinkPosesInPalm(plant, pregrasp.finger_positions, links)
    out = []
    names = pregrasp.scene.InstanceNames()
    for o, (obj, spec) in enumerate(zip(pregrasp.scene.objects, pregrasp.scene.Specs())):
        contacts = pregrasp.contacts[o] if pregrasp.contacts else None
        if contacts is None or not contacts.links:
            empty = np.zeros((0, 3))
            out.append(ObjectContactGeometry(names[o], [], empty, empty, empty, np.zeros(0)))
            continue
        X_OH = obj.X_WO.inverse() @ pregrasp.X_WH
        p_L = np.asarray(contacts.p_L, float)
        p_O = np.array([(X_OH @ X_HL[link]).multiply(p) for link, p in zip(contacts.links, p_L)])
        mesh: trimesh.Trimesh = spec.LoadMesh()
        closest, distance, triangle = trimesh.proximity.closest_point(mesh, p_O)
        outward = mesh.face_normals[triangle]
        inside = mesh.contains(p_O)
        gap = np.where(inside, -distance, distance)
        out.append(ObjectContactGeometry(names[o], list(contacts.links), p_L, closest,
                                         -outward, gap))
    return out


class HandActuation:
    """Maps generalized forces and Jacobians of the plant onto the hand's actuators.

    Columns are the hand's actuators in actuator order (the order of the
    ``hand.desired_state`` port). A coupled follower joint's column is added to its leader's
    with the coupling ratio, since the coupler constraint passes the follower's torque on to
    the actuated leader.

    Args:
        plant: a finalized station plant.
    """

    def __init__(self, plant: MultibodyPlant):
        hand_model = CachedHandModel()
        hand = plant.GetModelInstanceByName(HAND_INSTANCE)
        self.plant = plant
        self.actuator_indices = list(plant.GetJointActuatorIndices(hand))
        actuators = self.actuators
        self.joint_names = [a.joint().name() for a in actuators]
        self.effort_limits = np.array([a.effort_limit() for a in actuators])
        self.kp = np.array([a.get_controller_gains().p for a in actuators])
        self.kd = np.array([a.get_controller_gains().d for a in actuators])
        self.lower = np.array([a.joint().position_lower_limits()[0] for a in actuators])
        self.upper = np.array([a.joint().position_upper_limits()[0] for a in actuators])
        nv = plant.num_velocities()
        self.S = np.zeros((nv, len(actuators)))  # v-columns -> actuator columns
        column = {name: k for k, name in enumerate(self.joint_names)}
        for k, a in enumerate(actuators):
            self.S[a.joint().velocity_start(), k] = 1.0
        fingers = hand_model.finger_joints
        for follower, leader, ratio, _ in hand_model.couplings:
            joint = plant.GetJointByName(fingers[follower], hand)
            self.S[joint.velocity_start(), column[fingers[leader]]] += ratio
        self.finger_of_actuator = [_Finger(name) for name in self.joint_names]

    @property
    def actuators(self) -> list:
        """The hand's joint actuators, in actuator order.

        Resolved from their indices on every call. The lifting systems keep indices, not
        element references (actuators, joints, bodies, frames): a LeafSystem holding
        references to the elements of a plant inside a sub-diagram keeps its whole Diagram
        alive after use, through keep-alive links that Python's cycle collector cannot see.
        Every episode leaked its diagram that way (3.7 MB each; 17.7 GB over a 406 k-step PPO
        run); ``tests/test_lift_episode_memory.py`` checks that an episode's diagram is freed.
        """
        return [self.plant.get_joint_actuator(i) for i in self.actuator_indices]

    def ContactJacobian(self, context: Context, link: str, p_L: np.ndarray) -> np.ndarray:
        """(3, num_actuators) translational Jacobian of point p_L of ``link`` (world frame)."""
        hand = self.plant.GetModelInstanceByName(HAND_INSTANCE)
        frame = self.plant.GetBodyByName(link, hand).body_frame()
        J = self.plant.CalcJacobianTranslationalVelocity(
            context, JacobianWrtVariable.kV, frame, p_L, self.plant.world_frame(),
            self.plant.world_frame())
        return J @ self.S


def _Finger(name: str) -> str | None:
    lower = name.lower()
    return next((f for f in FINGER_PREFIXES if lower.startswith(f)), None)


def LinkFinger(link: str) -> str | None:
    """The finger ("ff", "mf", "rf", "lf", "th") a hand link belongs to; None for palm, wrist."""
    return _Finger(link)
