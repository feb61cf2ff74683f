"""A kinematic planning plant: the UR10e and hand, with the scene's objects welded in place.

Planners (IK, trajectory optimisation) need decision variables for the robot only, yet must
avoid the objects. Welding each object at its current pose turns it into fixed collision
geometry, so the plant's positions are exactly the 6 arm joints and the 24 hand joints.
"""

from pydrake.all import (
    AddMultibodyPlant,
    Diagram,
    DiagramBuilder,
    MultibodyPlant,
    MultibodyPlantConfig,
)

from mgdrake.objects import AddObject
from mgdrake.scene import TabletopScene
from mgdrake.station import AddRobot


def MakePlanningPlant(scene: TabletopScene) -> tuple[Diagram, MultibodyPlant]:
    """(diagram, plant) with the arm, hand, table and the scene's objects welded at X_WO."""
    builder = DiagramBuilder()
    # Continuous and contact-free: only kinematics and signed distances are used.
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.0), builder)
    AddRobot(plant, hand="arm")
    for obj, spec, name in zip(scene.objects, scene.Specs(), scene.InstanceNames()):
        body = AddObject(plant, spec=spec, name=name)
        plant.WeldFrames(plant.world_frame(), body.body_frame(), obj.X_WO)
    plant.Finalize()
    diagram = builder.Build()
    return diagram, plant
