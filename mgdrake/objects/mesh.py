"""Mesh input/output and validation for the object library.

Everything that touches a mesh file goes through here: loading a user mesh with clear
errors, writing OBJ files that Drake's renderer accepts (with vertex normals), hashing a
mesh for the decomposition cache, and sampling points on or inside an object.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import trimesh

from mgdrake.errors import InvalidMeshError, MeshNotFoundError

if TYPE_CHECKING:
    from mgdrake.objects.registry import ObjectSpec

# The formats trimesh reads reliably as a single triangle mesh.
MESH_SUFFIXES = (".obj", ".stl", ".ply")

# Seven decimals in metres is 0.1 um: far below any contact tolerance, and it keeps the
# committed OBJ files small.
_OBJ_DIGITS = 7


def LoadMeshFile(path: str | os.PathLike, *, name: str | None = None) -> trimesh.Trimesh:
    """Loads a mesh file as one watertight triangle mesh in the file's own units.

    Args:
        path: An ``.obj``, ``.stl`` or ``.ply`` file.
        name: The name used in error messages; defaults to the file name.

    Returns:
        The validated mesh, with consistent outward winding.

    Raises:
        MeshNotFoundError: The file does not exist or is not a supported mesh format.
        InvalidMeshError: The file is empty, unreadable, or not a closed surface.
    """
    path = Path(path).expanduser()
    label = name or path.name
    if not path.is_file():
        raise MeshNotFoundError(f"mesh file not found: '{path}' (check the path and spelling)")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise MeshNotFoundError(
            f"'{path}' is not a supported mesh file (suffix '{path.suffix}'); "
            f"convert it to one of {', '.join(MESH_SUFFIXES)}"
        )
    if path.stat().st_size == 0:
        raise InvalidMeshError(f"mesh '{label}' is empty: '{path}' has no data; re-export the mesh")
    try:
        # force='mesh' concatenates multi-part scenes; process=True merges duplicate vertices
        # so that triangle soups (STL) become a connected surface.
        mesh = trimesh.load(str(path), force="mesh", process=True)
    except Exception as error:  # trimesh raises many unrelated types on malformed files.
        raise InvalidMeshError(
            f"mesh '{label}' could not be read from '{path}': {error}; re-export it as a "
            "triangle mesh"
        ) from error
    return ValidateMesh(mesh, name=label)


def ValidateMesh(mesh: Any, *, name: str) -> trimesh.Trimesh:
    """Checks that a mesh is a usable closed solid, fixing only its orientation.

    Holes are deliberately not filled: a silent repair could change the shape the user
    meant, so we ask them to fix the file instead.

    Args:
        mesh: The loaded object (a ``trimesh.Trimesh`` is expected).
        name: The name used in error messages.

    Returns:
        The same mesh, with consistent, outward-facing triangles.

    Raises:
        InvalidMeshError: The mesh is empty, has non-finite vertices, is not watertight, or
            encloses no volume.
    """
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise InvalidMeshError(
            f"mesh '{name}' is empty (no triangles); export it as a triangle mesh with faces"
        )
    if not np.all(np.isfinite(mesh.vertices)):
        raise InvalidMeshError(
            f"mesh '{name}' has NaN or infinite vertex coordinates; re-export it"
        )
    if not mesh.is_watertight:
        open_edges = _CountOpenEdges(mesh)
        raise InvalidMeshError(
            f"mesh '{name}' is not watertight ({open_edges} open or non-manifold edges), so it "
            "has no well-defined volume or inside; close its holes (e.g. "
            "trimesh.repair.fill_holes, or MeshLab 'Close Holes') and export it again"
        )
    if not mesh.is_winding_consistent:
        trimesh.repair.fix_winding(mesh)
    if mesh.volume < 0:
        # Inside-out meshes are common exports; flipping them loses nothing.
        mesh.invert()
    if not mesh.is_volume or mesh.volume <= 0:
        raise InvalidMeshError(
            f"mesh '{name}' is closed but does not bound a positive volume (self-intersecting "
            "or degenerate triangles); repair it (e.g. with manifold3d or MeshLab) and export "
            "it again"
        )
    moments = np.linalg.eigvalsh(np.asarray(mesh.moment_inertia, dtype=float))
    if moments[0] <= 0 or moments[0] + moments[1] < moments[2] * (1 - 1e-9):
        # A surface that crosses itself can enclose a positive volume and still have no
        # physical inertia (Drake refuses it deep inside the plant).
        raise InvalidMeshError(
            f"mesh '{name}' crosses itself: its inertia is not that of a solid (principal "
            f"moments {', '.join(f'{m:.3g}' for m in moments)}); repair it (e.g. with "
            "manifold3d or MeshLab) and export it again"
        )
    return mesh


def _CountOpenEdges(mesh: trimesh.Trimesh) -> int:
    """Returns the number of edges not shared by exactly two triangles."""
    counts = np.bincount(mesh.edges_unique_inverse, minlength=len(mesh.edges_unique))
    return int(np.count_nonzero(counts != 2))


def CentreAtCom(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Returns a copy of a closed mesh translated so that its centre of mass is the origin.

    Drake bodies added by ``AddObject`` use the object frame as the body frame, so putting
    the origin at the centre of mass keeps the spatial inertia simple.

    Args:
        mesh: A watertight mesh.

    Returns:
        The translated copy.
    """
    centred = mesh.copy()
    centred.apply_translation(-np.asarray(mesh.center_mass))
    return centred


def ObjText(mesh: trimesh.Trimesh) -> str:
    """Formats a mesh as OBJ text with one vertex normal per vertex.

    Positions keep ``_OBJ_DIGITS`` decimals; normals only need four, which keeps the
    committed library small.

    Args:
        mesh: The mesh.

    Returns:
        The OBJ file contents.
    """
    vertices = np.asarray(mesh.vertices, dtype=float)
    normals = np.asarray(mesh.vertex_normals, dtype=float)
    faces = np.asarray(mesh.faces, dtype=np.int64) + 1  # OBJ indices start at 1.
    digits = _OBJ_DIGITS
    lines = [f"v {x:.{digits}f} {y:.{digits}f} {z:.{digits}f}" for x, y, z in vertices]
    lines += [f"vn {x:.4f} {y:.4f} {z:.4f}" for x, y, z in normals]
    lines += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in faces]
    return "\n".join(lines) + "\n"


def WriteObj(mesh: trimesh.Trimesh, path: str | os.PathLike) -> Path:
    """Writes a mesh as an OBJ file with vertex normals.

    Drake's VTK renderer rejects OBJ files without normals, so every OBJ we write has them.

    Args:
        mesh: The mesh to write.
        path: The destination file; parent folders are created.

    Returns:
        The path written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(ObjText(mesh))
    return path


def MeshHash(mesh: trimesh.Trimesh, *, parameters: dict[str, Any] | None = None) -> str:
    """Returns a sha256 hex digest of a mesh's geometry and the parameters applied to it.

    Args:
        mesh: The mesh; its vertices (as float64) and faces (as int64) are hashed.
        parameters: Extra JSON-serialisable settings that change the derived result (for
            example the convex decomposition parameters).

    Returns:
        The hex digest.
    """
    digest = hashlib.sha256()
    digest.update(np.ascontiguousarray(mesh.vertices, dtype="<f8").tobytes())
    digest.update(np.ascontiguousarray(mesh.faces, dtype="<i8").tobytes())
    digest.update(json.dumps(parameters or {}, sort_keys=True).encode())
    return digest.hexdigest()


def SampleSurfacePoints(spec: ObjectSpec, n: int, *, seed: int) -> np.ndarray:
    """Samples points spread evenly over an object's surface.

    Args:
        spec: The object.
        n: The number of points.
        seed: The random seed; the same seed gives the same points.

    Returns:
        An (n, 3) array of points in the object frame, metres.
    """
    points, _ = SampleSurfacePointsAndNormals(spec, n, seed=seed)
    return points


def SampleSurfacePointsAndNormals(
    spec: ObjectSpec, n: int, *, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Samples points spread evenly over an object's surface, with outward normals.

    Args:
        spec: The object.
        n: The number of points.
        seed: The random seed; the same seed gives the same points.

    Returns:
        ``(points, normals)``: two (n, 3) arrays in the object frame; normals are unit
        length and point out of the object.
    """
    if n <= 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    mesh = spec.LoadMesh()
    points, faces = trimesh.sample.sample_surface_even(mesh, n, seed=seed)
    if len(points) < n:
        # Even sampling rejects points that are too close and can come back short; top up
        # with plain area-weighted samples so callers always get n points.
        extra, extra_faces = trimesh.sample.sample_surface(mesh, n - len(points), seed=seed + 1)
        points = np.vstack([points, extra])
        faces = np.concatenate([faces, extra_faces])
    points, faces = points[:n], faces[:n]
    return np.asarray(points, dtype=float), np.asarray(mesh.face_normals[faces], dtype=float)


def ContainsPoints(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Tests which points lie inside a watertight mesh.

    Counts crossings of a vertical ray from each point (even-odd rule). This is several
    times faster than ``trimesh.Trimesh.contains`` without Embree, and exact for points
    whose ray misses the mesh's edges, which holds almost surely for sampled points.

    Args:
        mesh: A watertight mesh.
        points: An (n, 3) array.

    Returns:
        An (n,) boolean array, True inside.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    triangles = np.asarray(mesh.vertices, dtype=float)[np.asarray(mesh.faces)]
    e1, e2 = triangles[:, 1, :2] - triangles[:, 0, :2], triangles[:, 2, :2] - triangles[:, 0, :2]
    area = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]  # Twice the signed projected area.
    # Vertical triangles cannot be crossed by a vertical ray.
    triangles, area = triangles[area != 0], area[area != 0]
    low_x, high_x = triangles[:, :, 0].min(axis=1), triangles[:, :, 0].max(axis=1)
    inside = np.zeros(len(points), dtype=bool)
    order = np.argsort(points[:, 0])
    for start in range(0, len(order), 256):
        index = order[start:start + 256]
        chunk = points[index]
        # Sorting by x lets each chunk test only the triangles overlapping its x range.
        near = (low_x <= chunk[:, 0].max()) & (high_x >= chunk[:, 0].min())
        (x0, y0, z0), (x1, y1, z1), (x2, y2, z2) = (triangles[near, k].T for k in range(3))
        d = area[near]
        px, py, pz = chunk[:, :1], chunk[:, 1:2], chunk[:, 2:3]
        b0 = ((x1 - px) * (y2 - py) - (x2 - px) * (y1 - py)) / d
        b1 = ((x2 - px) * (y0 - py) - (x0 - px) * (y2 - py)) / d
        b2 = 1.0 - b0 - b1
        crossings = (b0 > 0) & (b1 > 0) & (b2 > 0) & (b0 * z0 + b1 * z1 + b2 * z2 > pz)
        inside[index] = np.count_nonzero(crossings, axis=1) % 2 == 1
    return inside


def SampleVolumePoints(spec: ObjectSpec, n: int, *, seed: int) -> np.ndarray:
    """Samples points uniformly inside an object.

    Args:
        spec: The object.
        n: The number of points.
        seed: The random seed; the same seed gives the same points.

    Returns:
        An (n, 3) array of points inside the object, in the object frame, metres.
    """
    mesh = spec.LoadMesh()
    rng = np.random.default_rng(seed)
    low, high = mesh.bounds
    fill = max(mesh.volume / float(np.prod(high - low)), 0.05)
    chunks: list[np.ndarray] = []
    found = 0
    while found < n:
        # Rejection sampling in the bounding box; oversample by the expected fill ratio.
        candidates = rng.uniform(low, high, size=(int(1.5 * (n - found) / fill) + 16, 3))
        inside = candidates[ContainsPoints(mesh, candidates)]
        chunks.append(inside)
        found += len(inside)
    return np.vstack(chunks)[:n]
