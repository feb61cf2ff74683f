"""Tests for the object library: committed meshes, convex pieces, user meshes, Drake bodies.

CPU only and offline. User-mesh tests redirect the decomposition cache to a temporary
folder through ``MGDRAKE_CACHE``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml
from scipy.spatial import ConvexHull

import mgdrake
from mgdrake.errors import (
    InvalidMeshError,
    MeshNotFoundError,
    MgdrakeError,
    ObjectTooLargeError,
    ObjectTooSmallError,
    UnknownObjectError,
)
from mgdrake.objects import (
    MIN_EXTENT,
    GetObjectSpec,
    LoadRegistry,
    ObjectNames,
    ObjectSpec,
    RegistryError,
    SampleSurfacePoints,
    SampleSurfacePointsAndNormals,
    SampleVolumePoints,
    decompose,
)

TRAIN = ["bulb", "camera", "cube", "cylinder", "duck", "knob", "mouse", "pear"]
OOD = ["bottle", "controller", "train", "strawberry"]
ALL = TRAIN + OOD
REGISTRY_FILE = mgdrake.OBJECTS_DIR / "objects.yaml"


@pytest.fixture(scope="module")
def registry() -> dict[str, ObjectSpec]:
    return LoadRegistry()


@pytest.fixture(scope="module")
def raw_entries() -> dict[str, dict]:
    return {entry["name"]: entry for entry in yaml.safe_load(REGISTRY_FILE.read_text())["objects"]}


@pytest.fixture()
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    root = tmp_path / "cache"
    monkeypatch.setenv("MGDRAKE_CACHE", str(root))
    return root


def test_registry_lists_the_library(registry: dict[str, ObjectSpec]) -> None:
    assert [n for n, s in registry.items() if s.split in ("train", "ood")] == ALL
    assert ObjectNames(split="train") == TRAIN
    assert ObjectNames(split="ood") == OOD
    for spec in registry.values():
        assert spec.visual_mesh.is_absolute()
        assert all(path.is_absolute() and path.is_file() for path in spec.collision_meshes)


@pytest.mark.parametrize("name", ALL)
def test_visual_mesh_is_a_hand_sized_solid(
    name: str, registry: dict[str, ObjectSpec], raw_entries: dict[str, dict]
) -> None:
    spec = registry[name]
    mesh = spec.LoadMesh()
    assert mesh.is_watertight and mesh.is_volume
    assert 300 <= len(mesh.faces) <= 6000
    assert 0.04 <= spec.extent <= 0.095
    assert 20e-6 <= spec.volume <= 90e-6
    # The origin is the centre of mass, up to the 0.1 um rounding of the OBJ file.
    np.testing.assert_allclose(spec.com, 0.0, atol=1e-6)
    assert spec.mass == pytest.approx(raw_entries[name]["density"] * spec.volume, rel=1e-9)
    assert "\nvn " in spec.visual_mesh.read_text()  # Drake's renderer needs normals.


@pytest.mark.parametrize("name", ALL)
def test_collision_pieces_are_convex_and_cover_the_mesh(
    name: str, registry: dict[str, ObjectSpec]
) -> None:
    spec = registry[name]
    pieces = spec.LoadCollisionMeshes()
    # CoACD gives at most 12; quartering the resting pieces adds a few (see
    # SplitSupportPieces).
    assert 1 <= len(pieces) <= 14
    equations = []
    for piece in pieces:
        hull = ConvexHull(piece.vertices)
        assert piece.volume == pytest.approx(hull.volume, rel=0.01)
        equations.append(hull.equations)
    points = SampleVolumePoints(spec, 1500, seed=1)
    # Signed distance-like depth outside each hull (max over its face planes); a point is
    # covered if it is inside at least one hull.
    depth = np.min([np.max(points @ eq[:, :3].T + eq[:, 3], axis=1) for eq in equations], axis=0)
    assert np.mean(depth <= 0.0) >= 0.99
    assert np.all(depth <= 1e-3)


def test_spec_inertia_matches_drake(registry: dict[str, ObjectSpec]) -> None:
    from pydrake.geometry import Mesh
    from pydrake.multibody.tree import CalcSpatialInertia

    spec = registry["duck"]
    drake = CalcSpatialInertia(Mesh(str(spec.visual_mesh), spec.scale), spec.density)
    ours = spec.CalcSpatialInertia()
    assert ours.get_mass() == pytest.approx(drake.get_mass(), rel=1e-6)
    np.testing.assert_allclose(
        ours.CalcRotationalInertia().CopyToFullMatrix3(),
        drake.CalcRotationalInertia().CopyToFullMatrix3(),
        rtol=1e-5, atol=1e-12,
    )


def test_registry_object_rescales_at_constant_density(registry: dict[str, ObjectSpec]) -> None:
    base = registry["pear"]
    half = GetObjectSpec("pear", scale=0.5)
    assert half.extent == pytest.approx(base.extent / 2, rel=1e-9)
    assert half.mass == pytest.approx(base.mass / 8, rel=1e-9)
    sized = GetObjectSpec("pear", target_size=0.05)
    assert sized.extent == pytest.approx(0.05, abs=1e-9)
    assert GetObjectSpec("pear") == base


def test_surface_samples(registry: dict[str, ObjectSpec]) -> None:
    spec = registry["knob"]
    points = SampleSurfacePoints(spec, 500, seed=3)
    assert points.shape == (500, 3)
    np.testing.assert_array_equal(points, SampleSurfacePoints(spec, 500, seed=3))
    mesh = spec.LoadMesh()
    _, distance, _ = trimesh.proximity.closest_point(mesh, points)
    assert np.max(distance) < 1e-6
    points, normals = SampleSurfacePointsAndNormals(spec, 200, seed=0)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-9)
    # Outward normals: stepping along them leaves the solid.
    assert not np.any(mesh.contains(points + 1e-3 * normals))


# ---------------------------------------------------------------------------------------
# Bad input.
# ---------------------------------------------------------------------------------------


def _Box(path: Path, size: float, *, drop_face: bool = False) -> Path:
    box = trimesh.creation.box((size, size, size))
    if drop_face:
        box = trimesh.Trimesh(box.vertices, box.faces[1:], process=False)
    box.export(path)
    return path


def test_missing_mesh_path(cache: Path, tmp_path: Path) -> None:
    missing = tmp_path / "nowhere" / "mug.obj"
    with pytest.raises(MeshNotFoundError, match="mug.obj") as info:
        GetObjectSpec(str(missing))
    assert isinstance(info.value, MgdrakeError)
    assert "not found" in str(info.value)


def test_empty_mesh_file(cache: Path, tmp_path: Path) -> None:
    empty = tmp_path / "empty.obj"
    empty.write_text("")
    with pytest.raises(InvalidMeshError, match="empty") as info:
        GetObjectSpec(empty)
    assert isinstance(info.value, MgdrakeError)
    # A file with text but no triangles is empty too.
    empty.write_text("# nothing here\nv 0 0 0\n")
    with pytest.raises(InvalidMeshError, match="empty"):
        GetObjectSpec(empty)


def test_open_mesh_is_rejected(cache: Path, tmp_path: Path) -> None:
    path = _Box(tmp_path / "open_box.stl", 0.05, drop_face=True)
    with pytest.raises(InvalidMeshError, match="not watertight") as info:
        GetObjectSpec(path)
    assert isinstance(info.value, MgdrakeError)
    assert "close its holes" in str(info.value)


@pytest.mark.parametrize("stem, size, error, says, scaled, scaled_says", [
    ("mug", 0.30, ObjectTooLargeError, ["'mug' is 30.0 cm across", "max 10.0 cm"],
     ("duck", 3.0), "'duck'"),
    ("bead", 0.001, ObjectTooSmallError, ["'bead' is 1.0 mm across", "at least 2.0 cm"],
     ("cube", 0.25), "'cube' is 10.1 mm across")])
def test_an_object_the_hand_cannot_grasp_is_refused(cache: Path, tmp_path: Path, stem, size,
                                                   error, says, scaled, scaled_says) -> None:
    path = _Box(tmp_path / f"{stem}.stl", size)
    with pytest.raises(error) as info:
        GetObjectSpec(path)
    assert isinstance(info.value, MgdrakeError)
    message = str(info.value)
    assert all(part in message for part in says), message
    assert "--scale" in message and "target_size" in message
    # Nothing was decomposed for a rejected object (for a tiny one that took minutes).
    assert not (cache / "convex").exists()
    with pytest.raises(error, match=scaled_says):
        GetObjectSpec(scaled[0], scale=scaled[1])
    # Rescaling fixes it.
    rescaled = GetObjectSpec(path, target_size=0.06, max_pieces=4)
    assert rescaled.extent == pytest.approx(0.06, abs=1e-6)


def test_an_object_just_above_the_smallest_size_is_accepted() -> None:
    assert MIN_EXTENT < GetObjectSpec("cube", scale=0.5).extent < 1.1 * MIN_EXTENT


def test_unknown_object_name(registry: dict[str, ObjectSpec]) -> None:
    with pytest.raises(UnknownObjectError) as info:
        GetObjectSpec("teapot")
    assert isinstance(info.value, MgdrakeError)
    message = str(info.value)
    assert "teapot" in message
    assert all(name in message for name in ALL)


def test_bad_scale_arguments() -> None:
    with pytest.raises(MgdrakeError, match="scale"):
        GetObjectSpec("duck", scale=-1.0)
    with pytest.raises(MgdrakeError, match="not both"):
        GetObjectSpec("duck", scale=1.0, target_size=0.05)


def test_registry_errors(tmp_path: Path) -> None:
    with pytest.raises(RegistryError, match="not found") as info:
        LoadRegistry(tmp_path / "missing.yaml")
    assert isinstance(info.value, MgdrakeError)
    bad = tmp_path / "bad.yaml"
    bad.write_text("objects: [{name: ghost, mesh: ghost/visual.obj, collision: [ghost/c.obj]}]\n")
    with pytest.raises(MeshNotFoundError, match="ghost"):
        LoadRegistry(bad)
    bad.write_text("objects: {not: a list}\n")
    with pytest.raises(RegistryError, match="'objects' list"):
        LoadRegistry(bad)
    (tmp_path / "m.obj").write_text("v 0 0 0\n")
    bad.write_text("objects: [{name: m, mesh: m.obj, collision: [], split: train}]\n")
    with pytest.raises(RegistryError, match="collision"):
        LoadRegistry(bad)


# ---------------------------------------------------------------------------------------
# User meshes.
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".stl", ".ply"])
def test_user_mesh_by_path(
    suffix: str, cache: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # An off-centre sphere in "millimetres" exercises rescaling and recentring.
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=17.0)
    sphere.apply_translation((5.0, -3.0, 40.0))
    path = tmp_path / f"ball{suffix}"
    sphere.export(path)

    tic = time.perf_counter()
    spec = GetObjectSpec(path, target_size=0.05)
    first = time.perf_counter() - tic
    assert spec.name == "ball" and spec.split == "user"
    # The spec records the factor applied to the file (34 "mm" to 5 cm), which rebuilds it.
    assert spec.scale == pytest.approx(0.05 / sphere.extents.max())
    assert spec.extent == pytest.approx(0.05, abs=1e-6)
    np.testing.assert_allclose(spec.com, 0.0, atol=1e-6)
    assert spec.mass == pytest.approx(500.0 * spec.volume)
    assert spec.friction == pytest.approx(0.9)
    assert len(spec.collision_meshes) >= 1
    assert spec.visual_mesh.parent.parent == cache / "convex"
    assert all(path.parent == spec.visual_mesh.parent for path in spec.collision_meshes)
    assert "\nvn " in spec.visual_mesh.read_text()
    assert not list((cache / "convex").glob(".tmp-*"))  # The staging folder was renamed.

    # The second load must come from the cache: decomposing again would fail.
    def Fail(*args: object, **kwargs: object) -> None:
        raise AssertionError("cache miss")

    monkeypatch.setattr(decompose, "ConvexDecomposition", Fail)
    tic = time.perf_counter()
    again = GetObjectSpec(path, target_size=0.05)
    second = time.perf_counter() - tic
    assert again == spec
    assert second < first


def test_user_mesh_density_and_friction_overrides(cache: Path, tmp_path: Path) -> None:
    path = _Box(tmp_path / "block.obj", 0.04)
    spec = GetObjectSpec(path, density=1000.0, friction=0.5, max_pieces=4)
    assert spec.mass == pytest.approx(1000.0 * 0.04**3, rel=1e-5)
    assert spec.friction == 0.5


# ---------------------------------------------------------------------------------------
# Drake.
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ALL)
def test_add_object_to_plant(name: str, registry: dict[str, ObjectSpec]) -> None:
    from pydrake.geometry import Box
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import (
        AddMultibodyPlantSceneGraph,
        ContactModel,
        CoulombFriction,
        DiscreteContactApproximation,
    )
    from pydrake.systems.framework import DiagramBuilder

    from mgdrake.objects import AddObject

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step=0.01)
    plant.set_discrete_contact_approximation(DiscreteContactApproximation.kSap)
    plant.set_contact_model(ContactModel.kPoint)
    # A table whose top face is z = 0.
    plant.RegisterCollisionGeometry(
        plant.world_body(), RigidTransform([0, 0, -0.025]), Box(0.6, 0.6, 0.05), "table",
        CoulombFriction(0.9, 0.9),
    )
    spec = registry[name]
    body = AddObject(plant, spec=spec)
    plant.Finalize()
    assert body.name() == name
    assert plant.GetModelInstanceName(body.model_instance()) == name
    assert body.is_floating_base_body()
    assert body.default_mass() == pytest.approx(spec.mass)
    assert len(plant.GetCollisionGeometriesForBody(body)) == len(spec.collision_meshes)
    builder.Build()


def _SettleOnTable(spec: ObjectSpec, *, hydroelastic: bool, friction: float,
                   table_size: float, drop_m: float, seconds: float):
    """Drops the object upright onto a table (SAP, 10 ms) and simulates it.

    Returns:
        (start pose, final pose, final spatial velocity) of the object.
    """
    from pydrake.geometry import (
        AddContactMaterial,
        AddRigidHydroelasticProperties,
        Box,
        ProximityProperties,
    )
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import (
        AddMultibodyPlantSceneGraph,
        ContactModel,
        CoulombFriction,
        DiscreteContactApproximation,
    )
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from mgdrake.objects import AddObject

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlantSceneGraph(builder, time_step=0.01)
    plant.set_discrete_contact_approximation(DiscreteContactApproximation.kSap)
    plant.set_contact_model(ContactModel.kHydroelasticWithFallback if hydroelastic
                            else ContactModel.kPoint)
    table = ProximityProperties()
    AddContactMaterial(dissipation=5.0, point_stiffness=2e4,
                       friction=CoulombFriction(friction, friction), properties=table)
    if hydroelastic:
        AddRigidHydroelasticProperties(0.01, table)
    plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([0, 0, -0.025]),
                                    Box(table_size, table_size, 0.05), "table", table)
    body = AddObject(plant, spec=spec, hydroelastic_modulus=1e5 if hydroelastic else None)
    plant.Finalize()
    simulator = Simulator(builder.Build())
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    # The identity orientation is the object's upright resting pose.
    start = RigidTransform([0.0, 0.0, drop_m - spec.LoadMesh().bounds[0, 2]])
    plant.SetFreeBodyPose(context, body, start)
    simulator.AdvanceTo(seconds)
    return (start, plant.EvalBodyPoseInWorld(context, body),
            plant.EvalBodySpatialVelocityInWorld(context, body))


@pytest.mark.parametrize("name", ALL)
def test_object_rests_upright_with_hydroelastic_contact(
    name: str, registry: dict[str, ObjectSpec]
) -> None:
    start, pose, velocity = _SettleOnTable(registry[name], hydroelastic=True, friction=0.9,
                                           table_size=0.6, drop_m=0.002, seconds=1.5)
    assert np.linalg.norm(velocity.translational()) < 1e-3
    assert np.linalg.norm(velocity.rotational()) < 1e-2
    # It settled where it was dropped, without toppling.
    assert np.linalg.norm(pose.translation()[:2] - start.translation()[:2]) < 5e-3
    assert pose.rotation().ToAngleAxis().angle() < np.radians(3)


@pytest.mark.parametrize("name", ALL)
def test_object_stays_put_upright_with_point_contact(
    name: str, registry: dict[str, ObjectSpec]
) -> None:
    start, pose, velocity = _SettleOnTable(registry[name], hydroelastic=False, friction=0.5,
                                           table_size=1.2, drop_m=0.0, seconds=3.0)
    # Point contact gives one contact point per geometry pair, so some jitter remains;
    # the resting pieces are quartered so that it stays small and the object stays put.
    assert np.linalg.norm(pose.translation() - start.translation()) < 2e-3
    assert pose.rotation().ToAngleAxis().angle() < np.radians(2)
    assert np.linalg.norm(velocity.translational()) < 0.02
