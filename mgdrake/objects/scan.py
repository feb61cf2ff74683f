"""Scanned meshes as they come: loose parts and debris joined or dropped, dense scans decimated.

A scan of a household object is rarely one tidy solid: it may carry specks of debris, the
object as several overlapping shells, or hundreds of thousands of triangles (CoACD, the SDF
grid and Drake's renderer slow down with each). ``PrepareScannedMesh`` fixes what a library
fixes without changing the shape the user meant, says so in a ``MeshRepairWarning``, and
refuses the rest with an ``InvalidMeshError`` that names what to fix. Decimation, the slow
step, is cached on disk by the mesh's hash (``DefaultCacheDir()/decimated``).
"""

import warnings
from pathlib import Path

import manifold3d
import numpy as np
import open3d as o3d
import trimesh

from mgdrake.errors import InvalidMeshError
from mgdrake.objects.decompose import DefaultCacheDir
from mgdrake.objects.mesh import LoadMeshFile, MeshHash, ObjText, ValidateMesh
from mgdrake.run_dir import AtomicWrite

# A mesh with more triangles is decimated to DECIMATED_FACES. The library's objects have
# 1-4k; a 10k-triangle surface is still within 0.2 % of a dense scan's volume (a 330k-face
# noisy sphere measured here) and decomposes in seconds.
MAX_FACES = 20_000
DECIMATED_FACES = 10_000
# The most the decimated volume may differ from the original's (else the scan is kept).
_MAX_VOLUME_CHANGE = 0.02
# A separate part with less than this share of the largest part's volume is debris.
DEBRIS_FRACTION = 0.01
# Parts closer than this share of the object's size belong together (procedural objects are
# convex blocks up to 2-3 % apart: pybullet's random_urdfs).
JOIN_GAP_FRACTION = 0.03


class MeshRepairWarning(UserWarning):
    """A user mesh was changed to be usable: debris dropped, shells joined, decimated."""


def LoadUserMesh(path, *, name: str | None = None) -> trimesh.Trimesh:
    """A user's mesh file, validated (``LoadMeshFile``) and prepared (``PrepareScannedMesh``),
    in the file's units."""
    name = name or Path(path).stem
    return PrepareScannedMesh(LoadMeshFile(path, name=name), name=name)


def PrepareScannedMesh(mesh: trimesh.Trimesh, *, name: str) -> trimesh.Trimesh:
    """Makes a validated mesh one solid of a manageable size.

    Args:
        mesh: a watertight mesh (``ValidateMesh``), in the file's units.
        name: the name used in warnings and errors.

    Returns:
        The mesh as it is, or joined (``JoinParts``) and decimated (``Decimate``).

    Raises:
        InvalidMeshError: it is several solids that do not touch.
    """
    return Decimate(JoinParts(mesh, name=name), name=name)


def JoinParts(mesh: trimesh.Trimesh, *, name: str) -> trimesh.Trimesh:
    """One solid from a mesh of several closed parts.

    Parts smaller than ``DEBRIS_FRACTION`` of the largest are dropped. The rest must hang
    together: each within ``JOIN_GAP_FRACTION`` of the object's size of another (a scan's
    overlapping shells, or an object built of touching convex blocks, as procedural object
    sets are); they are then joined by a boolean union (manifold3d), which merges those
    that overlap. A mesh with an inner, inward-facing shell is a hollow solid and is kept
    as it is.

    Raises:
        InvalidMeshError: some parts lie apart from the others: one rigid object cannot be
            two.
    """
    parts = mesh.split(only_watertight=False)
    if len(parts) <= 1:
        return mesh
    volumes = np.array([part.volume for part in parts])
    if np.any(volumes <= 0):
        return mesh  # an inner shell facing inward: a cavity, not a second object
    large = volumes >= DEBRIS_FRACTION * volumes.max()
    if not large.all():
        warnings.warn(f"mesh '{name}': dropped {int((~large).sum())} loose specks (each under "
                      f"{100 * DEBRIS_FRACTION:.0f} % of the object's volume)",
                      MeshRepairWarning, stacklevel=3)
    parts = [part for part, keep in zip(parts, large) if keep]
    if len(parts) == 1:
        return parts[0]
    groups = _Groups(parts, gap=JOIN_GAP_FRACTION * float(np.max(mesh.extents)))
    if len(groups) > 1:
        sizes = ", ".join(f"{float(np.max(trimesh.util.concatenate([parts[i] for i in g]).extents)):.3g}"
                          for g in groups)
        raise InvalidMeshError(
            f"mesh '{name}' is {len(groups)} separate solids that do not touch ({sizes} "
            f"file units across); one object is one rigid solid: save each object to its "
            f"own file and pass them as separate objects, or join the parts in the file")
    joined = ValidateMesh(trimesh.boolean.union(parts, engine="manifold"), name=name)
    warnings.warn(f"mesh '{name}': joined {len(parts)} touching or overlapping parts into one "
                  f"solid", MeshRepairWarning, stacklevel=3)
    return joined


def _Groups(parts: list[trimesh.Trimesh], *, gap: float) -> list[list[int]]:
    """The parts grouped by closeness: two parts closer than ``gap`` share a group."""
    solids = [manifold3d.Manifold(manifold3d.Mesh(
        vert_properties=np.asarray(p.vertices, np.float32),
        tri_verts=np.asarray(p.faces, np.uint32))) for p in parts]
    group = list(range(len(parts)))

    def Root(i: int) -> int:
        while group[i] != i:
            i = group[i]
        return i

    for i in range(len(parts)):
        for j in range(i + 1, len(parts)):
            if Root(i) != Root(j) and solids[i].min_gap(solids[j], gap) < gap:
                group[Root(j)] = Root(i)
    roots = sorted({Root(i) for i in range(len(parts))})
    return [[i for i in range(len(parts)) if Root(i) == r] for r in roots]


def Decimate(mesh: trimesh.Trimesh, *, name: str) -> trimesh.Trimesh:
    """The mesh with at most ``MAX_FACES`` triangles (open3d's quadric decimation).

    A decimation that opens the surface or moves its volume by more than 2 % is not used:
    the full mesh is kept, with a warning that it is slow.
    """
    if len(mesh.faces) <= MAX_FACES:
        return mesh
    key = MeshHash(mesh, parameters={"faces": DECIMATED_FACES, "version": 1})
    entry = DefaultCacheDir() / "decimated" / f"{key}.obj"
    if entry.is_file():
        return _Load(entry, name)
    source = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices),
                                       o3d.utility.Vector3iVector(mesh.faces))
    simple = source.simplify_quadric_decimation(target_number_of_triangles=DECIMATED_FACES)
    decimated = trimesh.Trimesh(np.asarray(simple.vertices), np.asarray(simple.triangles),
                                process=True)
    if (not decimated.is_watertight or not decimated.is_volume
            or abs(decimated.volume / mesh.volume - 1) > _MAX_VOLUME_CHANGE):
        warnings.warn(f"mesh '{name}' has {len(mesh.faces)} triangles and could not be "
                      f"decimated without opening it; it is used as it is (slow: simplify "
                      f"it to under {MAX_FACES} triangles, e.g. MeshLab 'Quadric Edge "
                      f"Collapse Decimation')", MeshRepairWarning, stacklevel=3)
        return mesh
    warnings.warn(f"mesh '{name}': decimated from {len(mesh.faces)} to "
                  f"{len(decimated.faces)} triangles", MeshRepairWarning, stacklevel=3)
    entry.parent.mkdir(parents=True, exist_ok=True)
    AtomicWrite(entry, ObjText(decimated))
    # Read back what was written, so that this run and the next (from the cache) use the
    # same vertices and so the same decomposition and resting-pose entries.
    return _Load(entry, name)


def _Load(path, name: str) -> trimesh.Trimesh:
    return ValidateMesh(trimesh.load(str(path), force="mesh", process=True), name=name)
