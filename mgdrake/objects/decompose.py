"""Convex decomposition of object meshes with CoACD, plus an on-disk cache.

Drake's point contact and its convex queries need convex collision geometry, so every
object's collision model is the union of a few convex pieces. The object generator and
user meshes loaded at run time share this one implementation.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Sequence
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

# open3d must be loaded before coacd: the other order makes `import open3d` fail with
# std::bad_cast (open3d 0.20, coacd 1.0.14).
import open3d  # noqa: F401  isort: skip
import coacd  # isort: skip
import manifold3d
import numpy as np
import trimesh

from mgdrake.errors import InvalidMeshError
from mgdrake.objects.mesh import MeshHash, WriteObj
from mgdrake.worker_pool import SpawnedPool

# Bump when the cache layout or the decomposition recipe changes, so old entries are not
# reused.
_CACHE_VERSION = 3

# Grid pitch that convex piece vertices are snapped to, m (see _CleanHull).
_HULL_GRID = 5e-5

# CoACD's default logging floods stdout with per-iteration progress.
coacd.set_log_level("error")


def DefaultCacheDir() -> Path:
    """Returns the root of mgdrake's file cache.

    Read at each call (not at import) so tests and users can redirect it by setting
    ``MGDRAKE_CACHE``.

    Returns:
        ``$MGDRAKE_CACHE`` if set, else ``~/.cache/mgdrake``.
    """
    return Path(os.environ.get("MGDRAKE_CACHE", "~/.cache/mgdrake")).expanduser()


def ConvexDecomposition(
    mesh: trimesh.Trimesh, *, threshold: float = 0.05, max_pieces: int = 12, seed: int = 0
) -> list[trimesh.Trimesh]:
    """Splits a watertight mesh into approximately convex pieces with CoACD.

    Args:
        mesh: A watertight mesh, in metres.
        threshold: CoACD's concavity threshold (relative to the mesh's size); smaller
            values give more, tighter pieces.
        max_pieces: The most pieces to return; CoACD merges pieces to stay below it.
        seed: CoACD's random seed, fixed so results are reproducible.

    Returns:
        The convex pieces, in the mesh's frame. Each is the convex hull of a CoACD part
        (vertices snapped to a 50 um grid, see ``_CleanHull``), so it is convex and
        watertight; together they cover the mesh.

    Raises:
        InvalidMeshError: CoACD returned no pieces.
    """
    # CoACD runs in a child process: on some meshes it aborts the whole process on a C++
    # assertion (measured: coacd 1.0.x on pybullet's random_urdfs/662), which no Python
    # handler catches; here that becomes a clear error instead of a dead app.
    with SpawnedPool(max_workers=1) as pool:
        future = pool.submit(_RunCoacd, np.asarray(mesh.vertices, dtype=float),
                             np.asarray(mesh.faces, dtype=int), threshold, max_pieces, seed)
        try:
            parts = future.result()
        except BrokenProcessPool as error:
            raise InvalidMeshError(
                "convex decomposition (CoACD) crashed on this mesh; it usually has "
                "self-intersecting or degenerate triangles: repair it (e.g. with manifold3d "
                "or MeshLab) and export it again") from error
    pieces = [_CleanHull(np.asarray(vertices)) for vertices in parts]
    pieces = [piece for piece in pieces if piece is not None]
    if not pieces:
        raise InvalidMeshError(
            "convex decomposition returned no pieces; the mesh may be degenerate (check that "
            "it is a closed solid with non-zero thickness)"
        )
    return pieces


def _RunCoacd(vertices: np.ndarray, faces: np.ndarray, threshold: float, max_pieces: int,
              seed: int) -> list[np.ndarray]:
    """CoACD's parts' vertices (run in a worker process, see ``ConvexDecomposition``)."""
    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(vertices, faces), threshold=threshold,
                            max_convex_hull=max_pieces, seed=seed)
    return [np.asarray(v) for v, _ in parts]


def SplitSupportPieces(
    pieces: Sequence[trimesh.Trimesh],
    *,
    support_z: float,
    min_supports: int = 4,
    tolerance: float = 5e-4,
) -> list[trimesh.Trimesh]:
    """Splits the pieces an object rests on into quadrants, for stable point contact.

    Drake's point contact yields one contact point per pair of geometries, so an object
    resting on a single flat convex piece is supported at one wandering point and rocks and
    sinks into the table. Cutting each resting piece into four by the vertical planes
    through the centre of its contact patch gives four contact points instead. A convex
    object (a single piece) is cut into octants instead, so that it has four supports on
    whichever face it lies. The union of the pieces is unchanged (a convex piece cut by a
    plane stays convex).

    Args:
        pieces: The convex pieces, in the object frame (z up in the resting pose).
        support_z: The height of the table plane in the object frame (the object's lowest
            point in its resting pose), m.
        min_supports: Objects resting on at least this many pieces are left as they are.
        tolerance: How close to ``support_z`` a piece must reach to count as resting, m.

    Returns:
        The pieces, with each resting piece replaced by its (up to four, or eight) parts.
    """
    resting = [piece.bounds[0, 2] <= support_z + tolerance for piece in pieces]
    if sum(resting) >= min_supports:
        return list(pieces)
    result: list[trimesh.Trimesh] = []
    for piece, rests in zip(pieces, resting):
        if not rests:
            result.append(piece)
            continue
        if len(pieces) == 1:
            centre, axes = np.asarray(piece.bounds.mean(axis=0)), (0, 1, 2)
        else:
            # Cut through the centre of the patch the piece rests on, so the quadrants
            # share the load.
            low = piece.vertices[piece.vertices[:, 2] <= support_z + tolerance]
            centre, axes = np.append(low[:, :2].mean(axis=0), 0.0), (0, 1)
        parts = [_ToManifold(piece)]
        for axis in axes:
            normal = np.eye(3)[axis]
            parts = [
                part.trim_by_plane(tuple(sign * normal), sign * centre[axis])
                for part in parts
                for sign in (1.0, -1.0)
            ]
        for part in parts:
            if part.is_empty() or part.volume() <= 0:
                continue
            hull = _CleanHull(np.asarray(part.to_mesh().vert_properties[:, :3]))
            if hull is not None:
                result.append(hull)
    return result


def _ToManifold(mesh: trimesh.Trimesh) -> manifold3d.Manifold:
    """Converts a watertight trimesh to a manifold3d solid."""
    return manifold3d.Manifold(
        manifold3d.Mesh(
            vert_properties=np.asarray(mesh.vertices, dtype=np.float32),
            tri_verts=np.asarray(mesh.faces, dtype=np.uint32),
        )
    )


def _CleanHull(vertices: np.ndarray) -> trimesh.Trimesh | None:
    """Returns the convex hull of points snapped to a fine grid.

    CoACD's hulls can contain vertices a few micrometres apart. Drake recomputes each hull
    and builds a tetrahedral mesh for hydroelastic contact, and such slivers give faces with
    a near-zero normal that make Drake throw. On a grid of pitch q distinct vertices are at
    least q apart and any non-degenerate triangle has an area of at least q^2 / 2; the hull
    moves by at most q * sqrt(3) / 2 (43 um), far below contact tolerances.

    Args:
        vertices: The piece's vertices, metres.

    Returns:
        The re-hulled piece (qhull also guarantees convexity and outward winding), or None
        for a piece too flat to have a volume.
    """
    snapped = np.unique(np.round(vertices / _HULL_GRID) * _HULL_GRID, axis=0)
    if len(snapped) < 4:
        return None
    try:
        hull = trimesh.Trimesh(snapped).convex_hull
    except Exception:  # qhull raises QhullError for flat point sets.
        return None
    return hull if hull.volume > 0 else None


def _Scaled(mesh: trimesh.Trimesh, factor: float) -> trimesh.Trimesh:
    """The mesh scaled by ``factor`` (itself when the factor is 1)."""
    return mesh if factor == 1.0 else mesh.copy().apply_scale(factor)


def CachedConvexDecomposition(
    mesh: trimesh.Trimesh,
    *,
    threshold: float = 0.05,
    max_pieces: int = 12,
    seed: int = 0,
    file_scale: float = 1.0,
    cache_dir: Path | None = None,
) -> tuple[Path, tuple[Path, ...]]:
    """Decomposes a mesh once and stores the visual mesh and pieces on disk.

    The pieces are CoACD's, with the pieces the mesh rests on (in its own z-up pose)
    quartered by ``SplitSupportPieces``, as for the library objects. The entry lives in
    ``<cache_dir>/convex/<sha256>/`` where the hash covers the mesh's vertices and faces and
    the decomposition parameters, so any change of size or shape gives a new entry. Entries
    are written to a temporary folder and renamed into place, so a crash or a concurrent
    process never leaves a half-written entry behind.

    The decomposition always runs on the mesh at its final size (CoACD's and the hull
    grid's tolerances are in metres); the files are written divided by ``file_scale``, so
    that an ``ObjectSpec`` with ``scale=file_scale`` (the factor the user gave for the
    source file) reproduces ``mesh`` exactly, and the scale it records rebuilds it.

    Args:
        mesh: The watertight mesh at its final size and frame (metres, origin at COM).
        threshold: CoACD's concavity threshold.
        max_pieces: The most CoACD pieces (before the resting pieces are quartered).
        seed: CoACD's random seed.
        file_scale: The scale the files are to be read at (they hold ``mesh / file_scale``).
        cache_dir: The cache root; defaults to ``DefaultCacheDir()``.

    Returns:
        ``(visual_path, piece_paths)``: ``visual.obj`` (the mesh with normals) and the
        ``piece_XXX.obj`` files, all in the mesh's frame, in units of ``file_scale`` m.
    """
    parameters = {
        "version": _CACHE_VERSION,
        "threshold": float(threshold),
        "max_pieces": int(max_pieces),
        "seed": int(seed),
    }
    if file_scale != 1.0:
        # Only when it is not 1, so that the entries written before it existed stay valid.
        parameters["file_scale"] = float(file_scale)
    root = (cache_dir or DefaultCacheDir()) / "convex"
    entry = root / MeshHash(mesh, parameters=parameters)
    manifest = entry / "manifest.json"
    if manifest.is_file():
        pieces = json.loads(manifest.read_text())["pieces"]
        return entry / "visual.obj", tuple(entry / piece for piece in pieces)

    pieces = ConvexDecomposition(mesh, threshold=threshold, max_pieces=max_pieces, seed=seed)
    # Same recipe as the library: assume the mesh's own z-up pose is its resting pose.
    pieces = SplitSupportPieces(pieces, support_z=float(mesh.bounds[0, 2]))
    root.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".tmp-", dir=root))
    try:
        WriteObj(_Scaled(mesh, 1.0 / file_scale), staging / "visual.obj")
        names = [f"piece_{index:03d}.obj" for index in range(len(pieces))]
        for piece, piece_name in zip(pieces, names):
            WriteObj(_Scaled(piece, 1.0 / file_scale), staging / piece_name)
        # The manifest is written last inside the staging folder; its presence in the final
        # folder marks a complete entry.
        (staging / "manifest.json").write_text(
            json.dumps({"parameters": parameters, "pieces": names}, indent=1)
        )
        if manifest.is_file():
            # Another process finished the same entry meanwhile; theirs is identical.
            return entry / "visual.obj", tuple(entry / name for name in names)
        if entry.exists():
            # A folder without a manifest is debris from a tool that bypassed this function.
            shutil.rmtree(entry, ignore_errors=True)
        try:
            os.rename(staging, entry)
        except OSError:
            # Another process finished the same entry first; theirs is identical.
            if not (entry / "manifest.json").is_file():
                raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return entry / "visual.obj", tuple(entry / name for name in names)
