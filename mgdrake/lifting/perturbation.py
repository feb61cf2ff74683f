"""Episode perturbations: object pose noise, randomised friction and mass (seeded).

The lifting evaluation protocol: every trial moves each object by up to
``position_noise_m`` in the table plane (uniform in a disc) and turns it by up to
``yaw_noise_deg`` about the vertical, draws each object's friction coefficient uniformly from
``friction_range`` and scales its mass (and rotational inertia) uniformly within
``mass_scale_range``. The friction is the object's own coefficient; Drake combines it with
the hand's 1.0 as 2 mu_o mu_h / (mu_o + mu_h), so [0.7, 1.2] gives a hand-object friction
of 0.82-1.09, and with the table's 0.5 a table-object friction of 0.58-0.71.

``SamplePerturbation`` draws the values; ``ApplyPerturbation`` writes friction and mass into
a station context (the plant's parameters and SceneGraph's proximity properties), and
``PerturbScene`` returns the moved scene, which becomes the station's default object poses.
"""

from dataclasses import dataclass, field

import numpy as np
from pydrake.all import (
    Context,
    CoulombFriction,
    MultibodyPlant,
    ProximityProperties,
    RigidTransform,
    RoleAssign,
    RotationMatrix,
    SceneGraph,
    SpatialInertia,
)

from mgdrake.scene import SceneObject, TabletopScene


@dataclass
class PerturbationConfig:
    """Ranges of the per-trial perturbations (all zero/one: the unperturbed pre-grasp).

    Attributes:
        position_noise_m: largest horizontal displacement of each object [m].
        yaw_noise_deg: largest rotation of each object about the vertical [deg].
        friction_range: [low, high] of each object's friction coefficient; empty keeps the
            registry's value.
        mass_scale_range: [low, high] of each object's mass factor.
    """

    position_noise_m: float = 0.005
    yaw_noise_deg: float = 0.0
    friction_range: list[float] = field(default_factory=lambda: [0.7, 1.2])
    mass_scale_range: list[float] = field(default_factory=lambda: [0.7, 1.3])


@dataclass
class Perturbation:
    """The values drawn for one trial, per object (scene order).

    Attributes:
        offsets_m: horizontal displacement [dx, dy] of each object [m].
        yaws_deg: rotation of each object about the vertical through its centre [deg].
        friction: each object's friction coefficient (None: unchanged).
        mass_scale: each object's mass factor.
    """

    offsets_m: list[list[float]] = field(default_factory=list)
    yaws_deg: list[float] = field(default_factory=list)
    friction: list[float] | None = None
    mass_scale: list[float] = field(default_factory=list)

    @staticmethod
    def Identity(num_objects: int) -> "Perturbation":
        """No perturbation: objects where the pre-grasp has them, registry friction and mass."""
        return Perturbation(offsets_m=[[0.0, 0.0]] * num_objects, yaws_deg=[0.0] * num_objects,
                            friction=None, mass_scale=[1.0] * num_objects)


def SamplePerturbation(config: PerturbationConfig, num_objects: int, *,
                       seed: int) -> Perturbation:
    """Draws one trial's perturbation; the same seed gives the same values."""
    rng = np.random.default_rng(seed)
    radius = config.position_noise_m * np.sqrt(rng.uniform(0, 1, num_objects))
    angle = rng.uniform(-np.pi, np.pi, num_objects)
    offsets = np.stack([radius * np.cos(angle), radius * np.sin(angle)], 1)
    yaws = rng.uniform(-config.yaw_noise_deg, config.yaw_noise_deg, num_objects)
    friction = (rng.uniform(*config.friction_range, num_objects).tolist()
                if config.friction_range else None)
    mass = rng.uniform(*config.mass_scale_range, num_objects)
    return Perturbation(offsets_m=offsets.tolist(), yaws_deg=yaws.tolist(), friction=friction,
                        mass_scale=mass.tolist())


def PerturbScene(scene: TabletopScene, perturbation: Perturbation) -> TabletopScene:
    """The scene with each object moved and turned as the perturbation says."""
    objects = []
    for obj, offset, yaw in zip(scene.objects, perturbation.offsets_m, perturbation.yaws_deg):
        X_WO = obj.X_WO
        R = RotationMatrix.MakeZRotation(np.radians(yaw)) @ X_WO.rotation()
        p = X_WO.translation() + [offset[0], offset[1], 0.0]
        objects.append(SceneObject.FromPose(obj.name, RigidTransform(R, p), scale=obj.scale,
                                            target_size=obj.target_size))
    return TabletopScene(objects=objects, seed=scene.seed)


def ApplyPerturbation(plant: MultibodyPlant, scene_graph: SceneGraph, context: Context,
                      bodies: list, perturbation: Perturbation) -> None:
    """Writes the friction and mass of each object body into a (root) diagram context."""
    plant_context = plant.GetMyMutableContextFromRoot(context)
    for k, body in enumerate(bodies):
        M = body.default_spatial_inertia()
        body.SetSpatialInertiaInBodyFrame(plant_context, SpatialInertia(
            mass=M.get_mass() * perturbation.mass_scale[k], p_PScm_E=M.get_com(),
            G_SP_E=M.get_unit_inertia()))
    if perturbation.friction is None:
        return
    sg_context = scene_graph.GetMyMutableContextFromRoot(context)
    inspector = scene_graph.model_inspector()
    for body, mu in zip(bodies, perturbation.friction):
        for geometry in plant.GetCollisionGeometriesForBody(body):
            properties = ProximityProperties(inspector.GetProximityProperties(geometry))
            properties.UpdateProperty("material", "coulomb_friction", CoulombFriction(mu, mu))
            scene_graph.AssignRole(sg_context, plant.get_source_id(), geometry, properties,
                                   RoleAssign.kReplace)
