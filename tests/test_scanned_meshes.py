"""Scanned meshes as they come: several parts, a hole through them, dense scans, thin necks.

Every mesh but one is generated here with trimesh (nothing downloaded; the one is a committed
pybullet mesh, tests/data/README.md); the decomposition cache is
redirected to a temporary folder.
"""

from pathlib import Path

import numpy as np
import pytest
import trimesh

from mgdrake.errors import InvalidMeshError
from mgdrake.objects import GetObjectSpec, LoadMeshFile, scan
from mgdrake.objects.resting import RestingPoses
from mgdrake.objects.scan import MAX_FACES, MeshRepairWarning
from mgdrake.objects.scan_shapes import BoxAndBallMesh, BulbMesh, NoisySphereMesh
from mgdrake.objects.sdf import MeshSignedDistance


@pytest.fixture(autouse=True)
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MGDRAKE_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def _Save(mesh: trimesh.Trimesh, path) -> str:
    mesh.export(path)
    return str(path)


def test_parts_are_joined_dropped_or_refused_with_what_to_fix(tmp_path):
    # Two solids 5 mm apart cannot be one rigid object.
    with pytest.raises(InvalidMeshError, match="2 separate solids.*its own file"):
        GetObjectSpec(_Save(BoxAndBallMesh(0.05, 0.015), tmp_path / "pair.stl"))
    # Overlapping shells (as scans have) are one solid: their union.
    with pytest.warns(MeshRepairWarning, match="joined 2 touching or overlapping parts"):
        joined = GetObjectSpec(_Save(BoxAndBallMesh(0.025, 0.015), tmp_path / "knob.stl"))
    assert joined.extent == pytest.approx(0.06, abs=1e-3)
    # Union volume: the cube plus the part of the ball outside it (not the sum of both).
    both = BoxAndBallMesh(0.025, 0.015).volume
    assert 0.04**3 < joined.volume < both - 1e-6
    # Blocks 0.5 mm apart (as procedural objects are built) hang together: one object.
    blocks = trimesh.util.concatenate([
        trimesh.creation.box([0.04, 0.04, 0.04]),
        trimesh.creation.box([0.03, 0.03, 0.03]).apply_translation([0.0355, 0, 0])])
    with pytest.warns(MeshRepairWarning, match="joined 2"):
        built = GetObjectSpec(_Save(blocks, tmp_path / "blocks.stl"))
    assert built.volume == pytest.approx(0.04**3 + 0.03**3, rel=1e-6)
    # A speck of debris is dropped, and does not count in the size.
    with pytest.warns(MeshRepairWarning, match="dropped 1 loose speck"):
        cleaned = GetObjectSpec(_Save(BoxAndBallMesh(0.035, 0.002), tmp_path / "dusty.stl"))
    assert cleaned.extent == pytest.approx(0.04, abs=1e-6)
    assert cleaned.volume == pytest.approx(0.04**3, rel=1e-6)


def test_a_torus_keeps_its_hole_and_rests_flat(tmp_path):
    torus = trimesh.creation.torus(major_radius=0.03, minor_radius=0.01)
    assert torus.euler_number == 0  # genus 1
    spec = GetObjectSpec(_Save(torus, tmp_path / "ring.stl"))
    mesh = spec.LoadMesh()
    assert mesh.euler_number == 0 and spec.extent == pytest.approx(0.08, abs=1e-3)
    centre = np.zeros((1, 3))  # the middle of the hole
    assert MeshSignedDistance(mesh, centre)[0] == pytest.approx(0.02, abs=1e-3)
    # The convex pieces leave the hole open: the hand may reach through it.
    assert not any(piece.contains(centre)[0] for piece in spec.LoadCollisionMeshes())
    poses, probabilities = RestingPoses(spec)
    assert np.all(np.abs(poses[:, 2, 2]) > 0.99)  # lying flat, one face or the other
    assert probabilities.sum() == pytest.approx(1.0)


def test_a_dense_scan_is_decimated_once_and_then_read_from_the_cache(tmp_path, monkeypatch):
    sphere = NoisySphereMesh()  # 81920 triangles
    path = _Save(sphere, tmp_path / "scan.stl")
    loaded = LoadMeshFile(path)
    with pytest.warns(MeshRepairWarning, match="decimated from 81920"):
        decimated = scan.Decimate(loaded, name="scan")
    assert len(decimated.faces) <= MAX_FACES and decimated.is_watertight
    assert decimated.volume == pytest.approx(sphere.volume, rel=0.01)

    def Fail(*args, **kwargs):
        raise AssertionError("decimated again")

    monkeypatch.setattr(scan.o3d.geometry.TriangleMesh, "simplify_quadric_decimation", Fail)
    again = scan.Decimate(loaded, name="scan")
    np.testing.assert_array_equal(again.vertices, decimated.vertices)
    # Through the registry (from the cache too): the spec's surface is the decimated one.
    spec = GetObjectSpec(path)
    assert len(spec.LoadMesh().faces) == len(decimated.faces)


def test_a_bulb_with_a_thin_neck_stands_on_its_base(tmp_path):
    # On its side the bulb rolls (the simulation has no rolling resistance), and trimesh
    # spreads that pose over 64 facets, each under the 2 % threshold; the pose it holds,
    # upright on its base, has 0.6 %. It used to be refused ("holds none of its 0 stable
    # resting poses"); the less likely poses are now tried when no likely one holds.
    spec = GetObjectSpec(_Save(BulbMesh(), tmp_path / "bulb.stl"), target_size=0.077)
    poses, probabilities = RestingPoses(spec)
    assert len(poses) >= 1 and probabilities.sum() == pytest.approx(1.0)
    assert np.all(poses[:, 2, 2] > 0.99)  # the object's z (base to glass) points up
    # A profile drawn the wrong way round makes a surface that crosses itself: refused
    # at load (Drake would throw on its inertia), not deep in the plant.
    with pytest.raises(InvalidMeshError, match="crosses itself"):
        GetObjectSpec(_Save(BulbMesh(crossed=True), tmp_path / "crossed.stl"))


def test_a_mesh_that_makes_coacd_abort_is_a_clear_error():
    # pybullet 3.2.7's random_urdfs/662/662.obj (zlib licence, tests/data/README.md):
    # CoACD aborts its process on a C++ assertion for it at this size; the decomposition
    # runs in a child process, so this is an error the app reports, not a dead process.
    path = Path(__file__).with_name("data") / "coacd_abort_662.obj"
    with pytest.raises(InvalidMeshError, match="CoACD.* crashed"):
        GetObjectSpec(path, target_size=0.07919404706496974)
