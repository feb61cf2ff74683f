"""A kinematic planning plant: the UR10e and hand, with the scene's objects welded in place.

Planners (IK, trajectory optimisation) need decision variables for the robot only, yet must
avoid the objects. Welding each object at its current pose turns it into fixed collision
geometry, so the plant's positions are exactly the 6 arm joints and the 24 hand joints.

The hand's collisions with itself are filtered out by default: the open hand's fingers are
2 mm apart, which would cap every clearance bound of the planners at 2 mm, while what the
reach must keep its distance from is the objects (whose placement is uncertain by a few
millimetres) and the table. A bound of its own, on ``MakeHandSelfPlant``'s plant, can keep
the fingers from passing through each other (``ReachConfig.hand_self_clearance``, off by
default): a path between two configurations free of self-contact need not be, and fingers
chosen one by one need not be either (a planned reach passed the middle and ring fingers'
proximal phalanges 5.9 mm through each other, and in simulation they pushed each other 0.2
rad off the path, into an object; ``benchmarks/RESULTS.md``).
"""

import functools

import numpy as np
from pydrake.all import (
    AddMultibodyPlant,
    BodyIndex,
    CollisionFilterDeclaration,
    Diagram,
    DiagramBuilder,
    MultibodyPlant,
    MultibodyPlantConfig,
)

from mgdrake.objects import AddObject
from mgdrake.robot import ARM_INSTANCE, HAND_INSTANCE, AddRobot
from mgdrake.scene import TabletopScene


def MakePlanningPlant(scene: TabletopScene, *, arm_range: float = np.pi,
                      hand_self_collisions: bool = False) -> tuple[Diagram, MultibodyPlant]:
    """(diagram, plant) with the arm, hand, table and the scene's objects welded at X_WO.

    Args:
        scene: the objects and their poses.
        arm_range: planning limits of every arm joint, +-arm_range [rad]. The UR10e allows
            +-2 pi, but solutions that far out wind the arm around a whole turn; planning
            within +-pi keeps the home, approach and pre-grasp on one branch.
        hand_self_collisions: keep the collision pairs between the hand's own links.
    """
    builder = DiagramBuilder()
    # Continuous and contact-free: only kinematics and signed distances are used.
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.0), builder)
    added = AddRobot(plant, hand="arm")
    for index in plant.GetJointIndices(added[ARM_INSTANCE]):
        joint = plant.get_joint(index)
        if joint.num_positions() == 1:
            joint.set_position_limits(np.maximum(joint.position_lower_limits(), -arm_range),
                                      np.minimum(joint.position_upper_limits(), arm_range))
    for obj, spec, name in zip(scene.objects, scene.Specs(), scene.InstanceNames()):
        body = AddObject(plant, spec=spec, name=name)
        plant.WeldFrames(plant.world_frame(), body.body_frame(), obj.X_WO)
    plant.Finalize()
    if not hand_self_collisions:
        hand = plant.GetBodyIndices(added[HAND_INSTANCE])
        geometries = plant.CollectRegisteredGeometries([plant.get_body(b) for b in hand])
        scene_graph.collision_filter_manager().Apply(
            CollisionFilterDeclaration().ExcludeWithin(geometries))
    diagram = builder.Build()
    return diagram, plant


def MakeHandSelfPlant() -> tuple[Diagram, MultibodyPlant]:
    """(diagram, plant) with the arm, hand and table, whose only collision pairs are between
    the hand's own links: the planners' check that the fingers keep out of each other.

    Its positions are those of every ``MakePlanningPlant`` plant (the objects there are
    welded), so a constraint on it applies to the planning plant's decision variables.
    """
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.0), builder)
    added = AddRobot(plant, hand="arm")
    plant.Finalize()
    hand_bodies = set(plant.GetBodyIndices(added[HAND_INSTANCE]))
    hand = plant.CollectRegisteredGeometries([plant.get_body(b) for b in hand_bodies])
    others = plant.CollectRegisteredGeometries(
        [plant.get_body(BodyIndex(b)) for b in range(plant.num_bodies())
         if BodyIndex(b) not in hand_bodies])
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(others).ExcludeBetween(hand, others))
    return builder.Build(), plant


@functools.lru_cache(maxsize=1)
def HandSelfPlant():
    """``MakeHandSelfPlant``'s (diagram, plant, context), built once per process (the
    context is shared: set its positions before each query)."""
    diagram, plant = MakeHandSelfPlant()
    return diagram, plant, plant.GetMyMutableContextFromRoot(diagram.CreateDefaultContext())


def HandSelfClearance(q: np.ndarray, *, links: set[str] | None = None,
                      horizon: float = 0.0) -> float:
    """The smallest signed distance between two of the hand's links at a planning plant's
    positions ``q``, over the pairs with a link named in ``links`` (None: every pair);
    ``horizon`` and above count as ``horizon`` [m]."""
    _, plant, context = HandSelfPlant()
    plant.SetPositions(context, q)
    query = plant.get_geometry_query_input_port().Eval(context)
    inspector = query.inspector()
    distances = [horizon]
    for pair in query.ComputeSignedDistancePairwiseClosestPoints(horizon):
        names = {plant.GetBodyFromFrameId(inspector.GetFrameId(g)).name()
                 for g in (pair.id_A, pair.id_B)}
        if links is None or names & links:
            distances.append(pair.distance)
    return min(distances)
