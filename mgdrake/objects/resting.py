"""Resting poses of an object on the table, checked by a short Drake drop.

``trimesh`` finds the quasi-static stable poses of the mesh (faces of its convex hull the
centre of mass projects into). Some of them are only marginally stable, and the simulated
object, with its convex pieces and point contact, rolls off them. Each candidate is
therefore simulated alone on the table for ``drop_time`` with the station's contact
settings, and only the poses it holds are kept.
"""

from functools import lru_cache

import numpy as np
from pydrake.all import (
    AddMultibodyPlant,
    DiagramBuilder,
    MultibodyPlantConfig,
    RigidTransform,
    Simulator,
)

from mgdrake.errors import PlacementError
from mgdrake.objects.drake_object import AddObject
from mgdrake.objects.registry import ObjectSpec
from mgdrake.robot import AddTable


def _Drift(spec: ObjectSpec, X_TO: np.ndarray, config: MultibodyPlantConfig,
           drop_time: float) -> tuple[float, float]:
    """(translation [m], rotation [rad]) the object moves in ``drop_time`` from X_TO."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(config, builder)
    AddTable(plant)
    body = AddObject(plant, spec=spec)
    plant.Finalize()
    X0 = RigidTransform(X_TO)
    plant.SetDefaultFloatingBaseBodyPose(body, X0)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    Simulator(diagram, context).AdvanceTo(drop_time)
    X = plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(context), body)
    return (float(np.linalg.norm(X.translation() - X0.translation())),
            float(X.rotation().InvertAndCompose(X0.rotation()).ToAngleAxis().angle()))


@lru_cache(maxsize=64)
def RestingPoses(spec: ObjectSpec, *, min_probability: float = 0.02, drop_time: float = 1.0,
                 max_drift: float = 1.5e-3, max_tilt: float = np.radians(3.0),
                 time_step: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Poses X_TO (object on the plane z = 0, origin at its COM) that the object holds.

    Args:
        spec: the object.
        min_probability: trimesh stable poses less likely than this are not tried.
        drop_time: simulated time of the drop check [s].
        max_drift: largest allowed displacement during the drop [m].
        max_tilt: largest allowed rotation during the drop [rad].
        time_step: the plant's step (SAP, point contact, as in the station).

    Returns:
        (poses (N, 4, 4), probabilities (N,) renormalised over the kept poses).

    Raises:
        PlacementError: the object holds none of its candidate poses.
    """
    transforms, probs = spec.LoadMesh().compute_stable_poses(n_samples=1)
    config = MultibodyPlantConfig(time_step=time_step, discrete_contact_approximation="sap",
                                  contact_model="point")
    keep = []
    for i in np.flatnonzero(probs >= min_probability):
        drift, tilt = _Drift(spec, transforms[i], config, drop_time)
        if drift <= max_drift and tilt <= max_tilt:
            keep.append(i)
    if not keep:
        raise PlacementError(f"'{spec.name}' holds none of its {len(probs)} stable resting "
                             f"poses in simulation; check its mesh and convex pieces")
    kept = probs[keep]
    return transforms[keep], kept / kept.sum()
