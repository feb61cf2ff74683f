"""Adds library or user objects to a Drake MultibodyPlant as free rigid bodies.

Each object becomes its own model instance with one body whose frame is the object frame
(origin at the centre of mass), a visual mesh, and one convex collision geometry per CoACD
piece with point-contact material properties.
"""

from __future__ import annotations

import colorsys
import hashlib
from collections.abc import Sequence

import numpy as np
from pydrake.geometry import (
    AddCompliantHydroelasticProperties,
    AddContactMaterial,
    Convex,
    Mesh,
    ProximityProperties,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import CoulombFriction, MultibodyPlant
from pydrake.multibody.tree import RigidBody

from mgdrake.objects.registry import ObjectSpec

# Hand-picked colours for the library objects, so they are recognisable in Meshcat and
# distinct from each other (RGBA).
_OBJECT_COLORS: dict[str, tuple[float, float, float, float]] = {
    "bulb": (0.95, 0.93, 0.75, 1.0),
    "camera": (0.20, 0.20, 0.22, 1.0),
    "cube": (0.85, 0.35, 0.15, 1.0),
    "cylinder": (0.20, 0.45, 0.85, 1.0),
    "duck": (1.00, 0.82, 0.10, 1.0),
    "knob": (0.75, 0.60, 0.25, 1.0),
    "mouse": (0.70, 0.72, 0.76, 1.0),
    "pear": (0.60, 0.78, 0.25, 1.0),
    "bottle": (0.30, 0.70, 0.55, 1.0),
    "controller": (0.35, 0.30, 0.55, 1.0),
    "train": (0.80, 0.10, 0.15, 1.0),
    "strawberry": (0.90, 0.15, 0.35, 1.0),
}


def ObjectColor(name: str) -> np.ndarray:
    """Returns the display colour of an object.

    Args:
        name: The object's name (or its spec's name).

    Returns:
        RGBA in [0, 1]: the library colour, or for other names a saturated colour whose hue
        is derived from the name, so repeated runs show the same colour.
    """
    if name in _OBJECT_COLORS:
        return np.array(_OBJECT_COLORS[name])
    hue = int(hashlib.sha256(name.encode()).hexdigest()[:8], 16) / 0xFFFFFFFF
    return np.array([*colorsys.hsv_to_rgb(hue, 0.65, 0.85), 1.0])


def AddObject(
    plant: MultibodyPlant,
    *,
    spec: ObjectSpec,
    name: str | None = None,
    point_contact_stiffness: float = 2e4,
    hunt_crossley_dissipation: float = 5.0,
    color: Sequence[float] | None = None,
    hydroelastic_modulus: float | None = None,
) -> RigidBody:
    """Adds an object as a free rigid body in its own model instance.

    The plant must be registered with a SceneGraph (e.g. via
    ``AddMultibodyPlantSceneGraph``) and not yet finalized. The body gets no joint, so
    Finalize() makes it a floating body.

    Args:
        plant: The plant to add to.
        spec: The object.
        name: The model-instance and body name; defaults to ``spec.name`` (give distinct
            names to add the same object twice).
        point_contact_stiffness: Point-contact stiffness of the collision pieces, N/m.
        hunt_crossley_dissipation: Hunt-Crossley dissipation, s/m (used by the TAMSI and
            lagged/similar contact approximations; SAP uses its relaxation time instead).
        color: RGBA of the visual mesh; defaults to ``ObjectColor(spec.name)``.
        hydroelastic_modulus: If given (Pa), the pieces also get compliant hydroelastic
            properties, used when the plant's contact model is hydroelastic (e.g.
            ``kHydroelasticWithFallback``); under ``kPoint`` they are ignored. With 1e5
            every library object comes to rest in its upright pose on a
            rigid-hydroelastic table at a 10 ms SAP time step. Stiffer values (1e6 and
            up) can make thin pieces (the train's roof, the camera's lens ring) bounce
            violently when they land flat at that step size.

    Returns:
        The new body; its frame is the object frame (origin at the centre of mass).
    """
    name = name or spec.name
    instance = plant.AddModelInstance(name)
    body = plant.AddRigidBody(name, instance, spec.CalcSpatialInertia())
    rgba = np.asarray(color if color is not None else ObjectColor(spec.name), dtype=float)
    X_BG = RigidTransform()  # Meshes are authored in the object frame.
    plant.RegisterVisualGeometry(
        body, X_BG, Mesh(str(spec.visual_mesh), spec.scale), f"{name}_visual", rgba
    )
    for index, piece in enumerate(spec.collision_meshes):
        properties = ProximityProperties()
        AddContactMaterial(
            dissipation=hunt_crossley_dissipation,
            point_stiffness=point_contact_stiffness,
            friction=CoulombFriction(spec.friction, spec.friction),
            properties=properties,
        )
        if hydroelastic_modulus is not None:
            # Convex shapes are not tessellated, so the resolution hint is unused.
            AddCompliantHydroelasticProperties(
                resolution_hint=1.0, hydroelastic_modulus=hydroelastic_modulus,
                properties=properties,
            )
        plant.RegisterCollisionGeometry(
            body, X_BG, Convex(str(piece), spec.scale), f"{name}_collision_{index:03d}",
            properties,
        )
    return body
