"""The object registry: named objects from ``objects/objects.yaml`` and user meshes.

``GetObjectSpec`` is the one entry point the rest of mgdrake uses to turn a name (``"duck"``)
or a mesh path (``"~/mug.stl"``) into an ``ObjectSpec``: absolute paths to a visual mesh and
its convex collision pieces, a uniform scale, a mass and a friction coefficient.
"""

from __future__ import annotations

import dataclasses
import functools
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import trimesh
import yaml

import mgdrake
from mgdrake.errors import (
    MeshNotFoundError,
    MgdrakeError,
    ObjectTooLargeError,
    ObjectTooSmallError,
    RegistryError,
    UnknownObjectError,
)
from mgdrake.objects.decompose import CachedConvexDecomposition, DefaultCacheDir
from mgdrake.objects.mesh import MESH_SUFFIXES, CentreAtCom, LoadMeshFile
from mgdrake.objects.scan import LoadUserMesh

if TYPE_CHECKING:
    from pydrake.multibody.tree import SpatialInertia

# Defaults for user meshes: a light plastic-like solid with a grippy surface, the same as
# the library objects.
DEFAULT_DENSITY = 500.0  # kg/m^3
DEFAULT_FRICTION = 0.9
# The largest object that fits in the Shadow Hand's grasp.
DEFAULT_MAX_EXTENT = 0.10  # m
# The smallest object the hand can grasp. The fingertips are 14 mm capsules (the URDF's distal
# collisions): an object under 2 cm has no room for the several contacts force closure needs,
# and synthesis on it only burns time (a 1 mm cube ran DFC for minutes with no candidate).
# The library's smallest object, the cube, is 4 cm across.
MIN_EXTENT = 0.02  # m
# The registry's splits: the library (objects/generate_objects.py) and a large procedural
# out-of-domain set (objects/make_procedural.py), whose registry lives in its own folder.
SPLITS = ("train", "ood", "ood_procedural")
SPLIT_REGISTRIES = ("ood_procedural/objects.yaml",)


@dataclass(frozen=True)
class ObjectSpec:
    """An object ready to be added to a Drake plant.

    The object frame is the visual mesh's frame (scaled by ``scale``); its origin is the
    centre of mass. Mesh files are never rewritten for a scale: Drake's ``Mesh`` and
    ``Convex`` shapes take the scale directly.

    Attributes:
        name: The object's name (the registry name, or the file stem of a user mesh).
        visual_mesh: Absolute path to the watertight visual mesh (OBJ, with normals).
        collision_meshes: Absolute paths to the convex collision pieces, same frame.
        scale: Uniform scale applied to the visual mesh and every collision piece. For a
            user mesh it is the factor applied to the source file (its files keep the
            source's units), so ``GetObjectSpec(path, scale=spec.scale)`` rebuilds the spec.
        mass: The mass in kg (already resolved from the density if needed).
        friction: Coulomb friction coefficient (static and dynamic).
        split: ``"train"`` or ``"ood"`` for library objects, ``"ood_procedural"`` for the
            procedural set, ``"user"`` for user meshes.
    """

    name: str
    visual_mesh: Path
    collision_meshes: tuple[Path, ...]
    scale: float = 1.0
    mass: float = 0.0
    friction: float = DEFAULT_FRICTION
    split: str = "train"

    def LoadMesh(self) -> trimesh.Trimesh:
        """Returns the scaled visual mesh in the object frame.

        Returns:
            A copy of the cached mesh (callers may modify it freely).
        """
        return self._mesh.copy()

    def LoadCollisionMeshes(self) -> list[trimesh.Trimesh]:
        """Returns the scaled convex collision pieces in the object frame.

        Returns:
            Copies of the cached pieces.
        """
        return [
            _LoadScaled(str(path), self.scale, _Mtime(path)).copy()
            for path in self.collision_meshes
        ]

    @property
    def _mesh(self) -> trimesh.Trimesh:
        # Shared, not copied: only read from it.
        return _LoadScaled(str(self.visual_mesh), self.scale, _Mtime(self.visual_mesh))

    @property
    def size(self) -> np.ndarray:
        """The axis-aligned bounding-box size (x, y, z) in the object frame, m."""
        return np.asarray(self._mesh.extents, dtype=float)

    @property
    def extent(self) -> float:
        """The largest bounding-box side in the object frame, m."""
        return float(np.max(self._mesh.extents))

    @property
    def volume(self) -> float:
        """The enclosed volume, m^3."""
        return float(self._mesh.volume)

    @property
    def density(self) -> float:
        """The mean density, kg/m^3."""
        return self.mass / self.volume

    @property
    def com(self) -> np.ndarray:
        """The centre of mass in the object frame, m (zero up to rounding)."""
        return np.asarray(self._mesh.center_mass, dtype=float)

    @property
    def inertia(self) -> np.ndarray:
        """The 3x3 rotational inertia about the centre of mass, object frame, kg m^2."""
        mesh = self._mesh
        # trimesh reports the inertia for its own density (mass = density * volume); the
        # tensor is linear in the mass, so rescale it to ours.
        return np.asarray(mesh.moment_inertia, dtype=float) * (self.mass / mesh.mass)

    def CalcSpatialInertia(self) -> SpatialInertia:
        """Returns the Drake spatial inertia about the object frame's origin.

        Returns:
            ``SpatialInertia`` of a uniform solid of mass ``self.mass`` filling the mesh,
            about the object origin, expressed in the object frame.
        """
        # deferred: pydrake (about a second) only for Drake; mgdrake.objects stays Drake-free
        from pydrake.multibody.tree import RotationalInertia, SpatialInertia

        i = self.inertia
        central = RotationalInertia(i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2])
        return SpatialInertia.MakeFromCentralInertia(self.mass, self.com, central)

    def Rescaled(self, factor: float) -> ObjectSpec:
        """Returns this object scaled uniformly by ``factor``, at the same density.

        Args:
            factor: The uniform scale factor relative to this spec's size.

        Returns:
            The rescaled spec; the mass scales with the volume (``factor ** 3``).
        """
        _CheckPositive(factor, "scale")
        return dataclasses.replace(self, scale=self.scale * factor, mass=self.mass * factor**3)


def _Mtime(path: Path) -> int:
    """Returns a file's modification time, so edits invalidate the mesh cache."""
    try:
        return path.stat().st_mtime_ns
    except OSError:
        return -1


@functools.lru_cache(maxsize=256)
def _LoadScaled(path: str, scale: float, mtime_ns: int) -> trimesh.Trimesh:
    """Loads and scales a mesh file; cached on (path, scale, modification time)."""
    del mtime_ns  # Only part of the cache key.
    mesh = LoadMeshFile(path)
    if scale != 1.0:
        mesh.apply_scale(scale)
    return mesh


def _CheckPositive(value: Any, what: str) -> float:
    """Returns ``value`` as a float, or raises if it is not a finite positive number."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = float("nan")
    if not np.isfinite(number) or number <= 0:
        raise MgdrakeError(f"{what} must be a positive number, got {value!r}")
    return number


def LoadRegistry(path: Path | None = None) -> dict[str, ObjectSpec]:
    """Reads the object registry.

    Args:
        path: The registry YAML file; defaults to ``mgdrake.OBJECTS_DIR / "objects.yaml"``,
            followed by the split registries of ``SPLIT_REGISTRIES`` that exist. Mesh paths
            in a file are relative to its folder.

    Returns:
        The objects by name, in file order.

    Raises:
        RegistryError: The file is missing, is not valid YAML, an entry is malformed, or
            two files name the same object.
        MeshNotFoundError: An entry names a mesh file that does not exist.
    """
    paths = [Path(path).expanduser().resolve()] if path is not None else [
        (mgdrake.OBJECTS_DIR / "objects.yaml").resolve()] + [
        p for p in (mgdrake.OBJECTS_DIR / r for r in SPLIT_REGISTRIES) if p.is_file()]
    if not paths[0].is_file():
        raise RegistryError(
            f"object registry not found: '{paths[0]}'; regenerate it with "
            "'python objects/generate_objects.py' or pass the right path"
        )
    # Copy so callers cannot corrupt the cached dicts.
    specs: dict[str, ObjectSpec] = {}
    for file in paths:
        more = _LoadRegistryCached(file, _Mtime(file))
        if set(more) & set(specs):
            raise RegistryError(f"object registry '{file}' names objects that another "
                                f"registry has: {', '.join(sorted(set(more) & set(specs)))}")
        specs.update(more)
    return specs


@functools.lru_cache(maxsize=8)
def _LoadRegistryCached(path: Path, mtime_ns: int) -> dict[str, ObjectSpec]:
    """Parses a registry file; cached on (path, modification time)."""
    del mtime_ns  # Only part of the cache key.
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise RegistryError(f"object registry '{path}' is not valid YAML: {error}") from error
    if not isinstance(data, dict) or not isinstance(data.get("objects"), list):
        raise RegistryError(f"object registry '{path}' must be a mapping with an 'objects' list")
    specs: dict[str, ObjectSpec] = {}
    for index, entry in enumerate(data["objects"]):
        spec = _ParseEntry(entry, index=index, root=path.parent, registry=path)
        if spec.name in specs:
            raise RegistryError(f"object registry '{path}': duplicate object name '{spec.name}'")
        specs[spec.name] = spec
    return specs


def _ParseEntry(entry: Any, *, index: int, root: Path, registry: Path) -> ObjectSpec:
    """Turns one registry entry into an ObjectSpec, with errors naming the entry."""
    where = f"object registry '{registry}', entry {index}"
    if not isinstance(entry, dict):
        raise RegistryError(f"{where}: expected a mapping, got {type(entry).__name__}")
    name = entry.get("name")
    if not isinstance(name, str) or not name:
        raise RegistryError(f"{where}: 'name' must be a non-empty string")
    where = f"object registry '{registry}', object '{name}'"

    def Resolve(relative: Any, field: str) -> Path:
        if not isinstance(relative, str) or not relative:
            raise RegistryError(f"{where}: '{field}' must be a path string")
        resolved = (root / relative).resolve()
        if not resolved.is_file():
            raise MeshNotFoundError(
                f"{where}: mesh file '{resolved}' not found; regenerate the library with "
                "'python objects/generate_objects.py'"
            )
        return resolved

    visual = Resolve(entry.get("mesh"), "mesh")
    collision = entry.get("collision")
    if not isinstance(collision, list) or not collision:
        raise RegistryError(f"{where}: 'collision' must be a non-empty list of convex pieces")
    pieces = tuple(Resolve(piece, "collision") for piece in collision)

    def Number(field: str, default: Any) -> float:
        try:
            return _CheckPositive(entry.get(field, default), f"{where}: '{field}'")
        except MgdrakeError as error:
            raise RegistryError(str(error)) from None

    scale = Number("scale", 1.0)
    friction = Number("friction", DEFAULT_FRICTION)
    split = entry.get("split", "train")
    if split not in SPLITS:
        raise RegistryError(f"{where}: 'split' must be one of {', '.join(SPLITS)}, got "
                            f"{split!r}")
    spec = ObjectSpec(
        name=name, visual_mesh=visual, collision_meshes=pieces, scale=scale, mass=1.0,
        friction=friction, split=split,
    )
    if entry.get("mass") is not None:
        mass = Number("mass", None)
    else:
        mass = Number("density", DEFAULT_DENSITY) * spec.volume
    return dataclasses.replace(spec, mass=mass)


def ObjectNames(
    *, split: str | None = None, registry: dict[str, ObjectSpec] | None = None
) -> list[str]:
    """Returns the registry's object names, optionally only those of one split.

    Args:
        split: one of ``SPLITS``, or None for all.
        registry: The registry; defaults to ``LoadRegistry()``.

    Returns:
        The names in registry order.
    """
    registry = LoadRegistry() if registry is None else registry
    return [name for name, spec in registry.items() if split is None or spec.split == split]


def GetObjectSpec(
    name_or_path: str | os.PathLike,
    *,
    scale: float | None = None,
    target_size: float | None = None,
    max_extent: float = DEFAULT_MAX_EXTENT,
    registry: dict[str, ObjectSpec] | None = None,
    density: float | None = None,
    mass: float | None = None,
    friction: float | None = None,
    decomposition_threshold: float = 0.05,
    max_pieces: int = 12,
) -> ObjectSpec:
    """Resolves a registry name or a mesh path to an ObjectSpec.

    A user mesh is validated, made one solid of at most ``scan.MAX_FACES`` triangles
    (``mgdrake.objects.scan``: debris dropped, shells joined, a dense scan decimated),
    scaled, recentred at its centre of mass and decomposed into convex pieces; the result
    is cached on disk (see ``CachedConvexDecomposition``), so later calls with the same
    mesh and size are fast.

    Args:
        name_or_path: A registry name (``"duck"``) or a path to an ``.obj``, ``.stl`` or
            ``.ply`` file (in metres, unless rescaled).
        scale: Uniform factor applied to the object's nominal size (the registry size, or
            the file's coordinates for a mesh path, e.g. 0.001 for a file in millimetres).
        target_size: The desired largest bounding-box extent in metres; exclusive with
            ``scale``.
        max_extent: The largest extent accepted, m.
        registry: The registry to look names up in; defaults to ``LoadRegistry()``.
        density: Overrides the density (kg/m^3); user meshes default to 500.
        mass: Overrides the mass (kg); exclusive with ``density``.
        friction: Overrides the friction coefficient; user meshes default to 0.9.
        decomposition_threshold: CoACD concavity threshold for user meshes.
        max_pieces: The most CoACD pieces for user meshes (resting pieces are then
            quartered, see ``SplitSupportPieces``).

    Returns:
        The resolved spec. Library objects keep their density when rescaled (the mass
        scales with the volume).

    Raises:
        UnknownObjectError: The name is neither a registry name nor an existing path.
        MeshNotFoundError: A mesh path does not exist or is not a supported format.
        InvalidMeshError: The mesh is empty, not watertight or degenerate.
        ObjectTooLargeError: The object is wider than ``max_extent`` after scaling.
        ObjectTooSmallError: The object is smaller than ``MIN_EXTENT`` after scaling.
        MgdrakeError: ``scale``, ``target_size``, ``density``, ``mass`` or ``friction`` is
            not a positive number, or exclusive options are combined.
    """
    if scale is not None and target_size is not None:
        raise MgdrakeError("give either scale or target_size, not both")
    if density is not None and mass is not None:
        raise MgdrakeError("give either density or mass, not both")
    for value, what in ((scale, "scale"), (target_size, "target_size"), (density, "density"),
                        (mass, "mass"), (friction, "friction")):
        if value is not None:
            _CheckPositive(value, what)

    text = os.fspath(name_or_path)
    registry = LoadRegistry() if registry is None else registry
    if text in registry:
        spec = registry[text]
        if scale is not None:
            spec = spec.Rescaled(scale)
        elif target_size is not None:
            spec = spec.Rescaled(target_size / spec.extent)
    else:
        path = Path(text).expanduser()
        looks_like_path = path.suffix.lower() in MESH_SUFFIXES or os.sep in text or "/" in text
        if not path.exists() and not looks_like_path:
            raise UnknownObjectError(
                f"unknown object '{text}': not a registry name and no such file; known "
                f"objects: {_Known(registry)}; or give a path to an "
                f"{'/'.join(MESH_SUFFIXES)} mesh"
            )
        spec = _UserMeshSpec(
            path, scale=scale, target_size=target_size, max_extent=max_extent,
            threshold=decomposition_threshold, max_pieces=max_pieces,
        )
    _CheckExtent(spec, max_extent)

    if density is not None:
        spec = dataclasses.replace(spec, mass=density * spec.volume)
    elif mass is not None:
        spec = dataclasses.replace(spec, mass=float(mass))
    if friction is not None:
        spec = dataclasses.replace(spec, friction=float(friction))
    return spec


def ScaleArgument(name_or_path: str | os.PathLike, mesh_scale: float, *,
                  registry: dict[str, ObjectSpec] | None = None) -> float | None:
    """The ``scale`` argument of ``GetObjectSpec`` (and ``SceneObject.scale``) that rebuilds a
    spec whose mesh scale (``ObjectSpec.scale``, what datasets and pre-grasp files store) is
    ``mesh_scale``.

    ``GetObjectSpec``'s ``scale`` is relative to the object's nominal size: a mesh file's own
    units, or a registry object's registry size. A registry object stored at mesh scale 0.005
    (the procedural split keeps the source files and their scales) is rebuilt by the factor
    over its registry scale, not by 0.005 again.

    Returns:
        ``mesh_scale`` for a mesh path; for a registry name, the factor over its registry
        scale, or None when that is the registry's own (to rounding).
    """
    text = os.fspath(name_or_path)
    registry = LoadRegistry() if registry is None else registry
    if text not in registry:
        return float(mesh_scale)
    factor = float(mesh_scale) / registry[text].scale
    return None if abs(factor - 1.0) < 1e-9 else factor


def _Known(registry: dict[str, ObjectSpec]) -> str:
    """The library's names, and how many more the large splits hold."""
    library = [name for name, spec in registry.items() if spec.split in ("train", "ood")]
    others = len(registry) - len(library)
    return (", ".join(library) or "(registry is empty)") + (
        f" (and {others} of the other splits: ObjectNames(split=...))" if others else "")


def _CheckExtent(spec: ObjectSpec, max_extent: float) -> None:
    """Raises if ``spec`` is wider than ``max_extent`` or smaller than ``MIN_EXTENT``."""
    _RaiseIfNotGraspable(spec.name, spec.extent, max_extent)


def _RaiseIfNotGraspable(name: str, extent: float, max_extent: float) -> None:
    """Raises ObjectTooLargeError or ObjectTooSmallError naming the object, its size and
    the fix."""
    if extent < MIN_EXTENT:
        raise ObjectTooSmallError(
            f"'{name}' is {1000 * extent:.1f} mm across; the hand grasps objects of at least "
            f"{100 * MIN_EXTENT:.1f} cm: rescale it with --scale or target_size")
    if extent <= max_extent:
        return
    hint = ""
    if extent > 1.0:
        # A metre-sized "object" is nearly always a file in millimetres or centimetres.
        hint = " (is the file in millimetres? try scale=0.001)"
    raise ObjectTooLargeError(
        f"'{name}' is {100 * extent:.1f} cm across; objects must fit in the hand (max "
        f"{100 * max_extent:.1f} cm): rescale it with --scale or target_size{hint}"
    )


def _UserMeshSpec(
    path: Path,
    *,
    scale: float | None,
    target_size: float | None,
    max_extent: float,
    threshold: float,
    max_pieces: int,
) -> ObjectSpec:
    """Validates, rescales, recentres and decomposes a user mesh file (memoised)."""
    path = path.expanduser().resolve()

    def Cached() -> ObjectSpec:
        return _UserMeshSpecCached(
            path, _Mtime(path), os.fspath(DefaultCacheDir()), scale=scale,
            target_size=target_size, max_extent=max_extent, threshold=threshold,
            max_pieces=max_pieces)

    spec = Cached()
    if not spec.visual_mesh.is_file():
        # The disk cache was cleared under us: decompose again.
        _UserMeshSpecCached.cache_clear()
        spec = Cached()
    return spec


@functools.lru_cache(maxsize=64)
def _UserMeshSpecCached(path: Path, mtime_ns: int, cache_dir: str, *, scale: float | None,
                        target_size: float | None, max_extent: float, threshold: float,
                        max_pieces: int) -> ObjectSpec:
    """``_UserMeshSpec``, cached on the file (and its modification time) and the cache root:
    every stage asks for the scene's specs again, and a scan takes a second to load."""
    del mtime_ns  # Only part of the cache key.
    name = path.stem
    mesh = LoadUserMesh(path, name=name)
    if target_size is not None:
        scale = target_size / float(np.max(mesh.extents))
    scale = 1.0 if scale is None else float(scale)
    if scale != 1.0:
        mesh.apply_scale(scale)
    mesh = CentreAtCom(mesh)
    # Check before decomposing: CoACD on a wrongly scaled mesh is wasted time.
    _RaiseIfNotGraspable(name, float(np.max(mesh.extents)), max_extent)
    # The files keep the source file's units and the spec its scale, so that the scale a
    # pre-grasp or a dataset records with the path (``ObjectSpec.scale``) rebuilds this spec.
    visual, pieces = CachedConvexDecomposition(
        mesh, threshold=threshold, max_pieces=max_pieces, file_scale=scale,
        cache_dir=Path(cache_dir))
    spec = ObjectSpec(
        name=name, visual_mesh=visual, collision_meshes=pieces, scale=scale, mass=1.0,
        friction=DEFAULT_FRICTION, split="user",
    )
    return dataclasses.replace(spec, mass=DEFAULT_DENSITY * spec.volume)
