"""Resting poses of an object on the table, checked by a Drake drop as long as a reach.

``trimesh`` finds the quasi-static stable poses of the mesh (faces of its convex hull the
centre of mass projects into). Some of them are only marginally stable, and the simulated
object, with its convex pieces and point contact, rolls off them; the simulation has no
rolling resistance, so a round object on its side (a bulb) may rock for seconds and then
roll away. The objects wait on the table while the arm reaches (the measured reaches take
9-13 s), so each candidate is simulated alone on the table for ``hold_time`` with the
station's contact settings, and only the poses it settles into and then holds the whole
time are kept. The check is cached on disk by the object's geometry and physics
(``DefaultCacheDir()/resting``). When none of the likely poses holds, the unlikely ones are
tried (``_Fallback``): a round object's side pose is spread over many hull facets that all
roll, and the pose it holds (a bulb upright on its base) is one trimesh finds unlikely.
"""

import dataclasses
import hashlib
import json
import os
import tempfile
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
from mgdrake.objects.decompose import DefaultCacheDir
from mgdrake.objects.drake_object import AddObject
from mgdrake.objects.mesh import MeshHash
from mgdrake.objects.registry import ObjectSpec
from mgdrake.robot import AddTable

# Bump when the check changes, so old cache entries are not reused.
_CACHE_VERSION = 2
# How long a resting pose must hold [s]: the objects wait while the arm reaches (9-13 s
# measured) and the fingers squeeze.
HOLD_TIME_S = 20.0
# How often the drop is checked against the bounds (it stops at the first miss) [s].
_CHECK_PERIOD_S = 0.5
# When no likely pose holds: the most unlikely poses simulated, and how close (deg) a pose's
# downward direction must be to a failed one's to count as the same roll (``_Fallback``).
_MAX_FALLBACK = 100
_SAME_FACET_DEG = 10.0
# The check's bounds and plant step (RestingPoses' defaults).
SETTLE_TIME_S = 1.0
MAX_DRIFT_M = 1.5e-3
MAX_TILT_RAD = float(np.radians(3.0))
TIME_STEP_S = 0.01


def _Drift(X: RigidTransform, X0: RigidTransform) -> tuple[float, float]:
    """(translation [m], rotation [rad]) from X0 to X."""
    return (float(np.linalg.norm(X.translation() - X0.translation())),
            float(X.rotation().InvertAndCompose(X0.rotation()).ToAngleAxis().angle()))


def PoseHolds(spec: ObjectSpec, X_TO: np.ndarray, config: MultibodyPlantConfig, *,
              settle_time: float, hold_time: float, max_drift: float, max_tilt: float
              ) -> bool:
    """Whether the object dropped at X_TO settles within the bounds by ``settle_time`` and
    then stays within them of its settled pose until ``hold_time`` (checked every
    ``_CHECK_PERIOD_S``; it stops at the first miss). Settling may rock the object by a
    few degrees for a moment; a pose that holds does not move on afterwards."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(config, builder)
    AddTable(plant)
    body = AddObject(plant, spec=spec)
    plant.Finalize()
    X0 = RigidTransform(X_TO)
    plant.SetDefaultFloatingBaseBodyPose(body, X0)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyContextFromRoot(context)
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(settle_time)
    X_settled = plant.EvalBodyPoseInWorld(plant_context, body)
    reference = X0
    for t in [settle_time, *np.arange(settle_time + _CHECK_PERIOD_S, hold_time + 1e-9,
                                      _CHECK_PERIOD_S)]:
        simulator.AdvanceTo(float(t))
        drift, tilt = _Drift(plant.EvalBodyPoseInWorld(plant_context, body), reference)
        if drift > max_drift or tilt > max_tilt:
            return False
        reference = X_settled
    return True


def _CacheKey(spec: ObjectSpec, parameters: dict) -> str:
    """The object's geometry (visual mesh and collision pieces) and physics, with the
    check's parameters."""
    pieces = hashlib.sha256()
    for path in spec.collision_meshes:
        pieces.update(path.read_bytes())
    return MeshHash(spec.LoadMesh(), parameters={
        **parameters, "version": _CACHE_VERSION, "pieces": pieces.hexdigest(),
        "scale": spec.scale, "mass": spec.mass, "friction": spec.friction})


@lru_cache(maxsize=64)
def RestingPoses(spec: ObjectSpec, *, min_probability: float = 0.02,
                 settle_time: float = SETTLE_TIME_S, hold_time: float = HOLD_TIME_S,
                 max_drift: float = MAX_DRIFT_M, max_tilt: float = MAX_TILT_RAD,
                 time_step: float = TIME_STEP_S) -> tuple[np.ndarray, np.ndarray]:
    """Poses X_TO (object on the plane z = 0, origin at its COM) that the object holds.

    Args:
        spec: the object.
        min_probability: trimesh stable poses less likely than this are not tried.
        settle_time: when the dropped object must have settled within the bounds [s].
        hold_time: until when it must then stay within them of its settled pose [s].
        max_drift: largest allowed displacement while settling, and after it [m].
        max_tilt: largest allowed rotation while settling, and after it [rad].
        time_step: the plant's step (SAP, point contact, as in the station).

    Returns:
        (poses (N, 4, 4), probabilities (N,) renormalised over the kept poses).

    Raises:
        PlacementError: the object holds none of its candidate poses, nor of the less
            likely ones tried after them.
    """
    transforms, probs = spec.LoadMesh().compute_stable_poses(n_samples=1)
    candidates = np.flatnonzero(probs >= min_probability)
    parameters = {"min_probability": min_probability, "settle_time": settle_time,
                  "hold_time": hold_time,
                  "max_drift": max_drift, "max_tilt": max_tilt, "time_step": time_step}
    entry = DefaultCacheDir() / "resting" / f"{_CacheKey(spec, parameters)}.json"
    record = json.loads(entry.read_text()) if entry.is_file() else {}
    # An entry that kept nothing from before the fallback existed is checked again.
    if not record or (not record["kept"] and "fallback" not in record):
        config = _PlantConfig(time_step)

        def Holds(i: int) -> bool:
            return PoseHolds(spec, transforms[i], config, settle_time=settle_time,
                             hold_time=hold_time, max_drift=max_drift, max_tilt=max_tilt)

        keep = [int(i) for i in candidates if Holds(i)]
        record = {"object": spec.name, "parameters": parameters,
                  "candidates": candidates.tolist(), "kept": keep}
        if not keep:
            rest = [int(i) for i in np.argsort(-probs, kind="stable")
                    if probs[i] < min_probability]
            tried, keep = _Fallback(transforms, rest, Holds)
            record.update(kept=keep, fallback=tried)
        _WriteAtomically(entry, record)
    keep = record["kept"]
    if not keep:
        tried = len(record["candidates"]) + len(record.get("fallback", []))
        raise PlacementError(f"'{spec.name}' holds none of the {tried} stable resting poses "
                             f"tried for {hold_time:.0f} s in simulation; check its "
                             f"mesh and convex pieces")
    kept = probs[keep]
    return transforms[keep], kept / kept.sum()


def _PlantConfig(time_step: float) -> MultibodyPlantConfig:
    """The station's contact settings (SAP, point contact)."""
    return MultibodyPlantConfig(time_step=time_step, discrete_contact_approximation="sap",
                                contact_model="point")


def RestingPoseRobustness(spec: ObjectSpec, *, frictions: list[float],
                          mass_scales: list[float]) -> list[list[bool]]:
    """Whether each pose ``RestingPoses`` keeps (in its order) still holds with the object's
    friction coefficient and mass changed, as the lifting protocol changes them per trial:
    row k, column (i, j) flattened over ``frictions`` x ``mass_scales``. The check is the
    one ``RestingPoses`` makes (its default bounds, ``hold_time`` ``HOLD_TIME_S``); a pose
    that fails some column can roll away in a trial while the arm reaches."""
    poses, _ = RestingPoses(spec)
    config = _PlantConfig(TIME_STEP_S)
    return [[PoseHolds(dataclasses.replace(spec, friction=mu, mass=spec.mass * scale), X_TO,
                       config, settle_time=SETTLE_TIME_S, hold_time=HOLD_TIME_S,
                       max_drift=MAX_DRIFT_M, max_tilt=MAX_TILT_RAD)
             for mu in frictions for scale in mass_scales]
            for X_TO in poses]


def _Fallback(transforms: np.ndarray, order: list[int], holds) -> tuple[list[int], list[int]]:
    """Tries the less likely poses, in ``order``, when none of the likely ones held.

    A round object's likeliest pose, on its side, is split among the many facets of its
    hull, each below ``min_probability``, and in the simulation (no rolling resistance) it
    rolls off all of them; the pose it holds (a bulb upright on its base) is then one of
    the unlikely ones. A pose whose downward direction (in the object frame) is within
    ``_SAME_FACET_DEG`` of one that already failed is the same roll and is skipped; at most
    ``_MAX_FALLBACK`` are simulated.

    Returns:
        (the poses simulated, those that held), as indices into ``transforms``.
    """
    down = -transforms[:, 2, :3]  # the table's -z in the object frame: R_TO^T (0, 0, -1)
    failed: list[int] = []
    tried, keep = [], []
    for i in order:
        if len(tried) >= _MAX_FALLBACK:
            break
        if failed and np.max(down[failed] @ down[i]) > np.cos(np.radians(_SAME_FACET_DEG)):
            continue
        tried.append(int(i))
        (keep if holds(i) else failed).append(int(i))
    return tried, keep


def _WriteAtomically(path, record: dict) -> None:
    """Writes a cache entry by renaming a finished file into place (concurrent processes
    write identical entries)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", dir=path.parent)
    with os.fdopen(fd, "w") as f:
        json.dump(record, f)
    os.replace(tmp, path)
