"""The object library: named objects, user meshes, convex decomposition and Drake bodies.

Typical use::

    from mgdrake.objects import AddObject, GetObjectSpec

    spec = GetObjectSpec("duck")                      # or a path: "~/mug.stl"
    body = AddObject(plant, spec=spec, name="duck_0")

``AddObject`` needs pydrake; it is imported on first use so that tools that only need the
meshes (the generator, grasp synthesis) stay fast to start.
"""

from typing import Any

from mgdrake.objects.decompose import (
    CachedConvexDecomposition,
    ConvexDecomposition,
    DefaultCacheDir,
    SplitSupportPieces,
)
from mgdrake.objects.mesh import (
    MESH_SUFFIXES,
    CentreAtCom,
    ContainsPoints,
    LoadMeshFile,
    MeshHash,
    SampleSurfacePoints,
    SampleSurfacePointsAndNormals,
    SampleVolumePoints,
    ValidateMesh,
    WriteObj,
)
from mgdrake.objects.registry import (
    DEFAULT_DENSITY,
    DEFAULT_FRICTION,
    DEFAULT_MAX_EXTENT,
    MIN_EXTENT,
    GetObjectSpec,
    LoadRegistry,
    ObjectNames,
    ObjectSpec,
    RegistryError,
    ScaleArgument,
)

__all__ = [
    "AddObject",
    "CachedConvexDecomposition",
    "CentreAtCom",
    "ContainsPoints",
    "ConvexDecomposition",
    "DEFAULT_DENSITY",
    "DEFAULT_FRICTION",
    "DEFAULT_MAX_EXTENT",
    "MIN_EXTENT",
    "DefaultCacheDir",
    "GetObjectSpec",
    "LoadMeshFile",
    "LoadRegistry",
    "MESH_SUFFIXES",
    "MeshHash",
    "ObjectColor",
    "ObjectNames",
    "ObjectSpec",
    "RegistryError",
    "SampleSurfacePoints",
    "SampleSurfacePointsAndNormals",
    "SampleVolumePoints",
    "ScaleArgument",
    "SplitSupportPieces",
    "ValidateMesh",
    "WriteObj",
]


def __getattr__(name: str) -> Any:
    # Importing pydrake costs about a second; defer it until a Drake helper is used.
    if name in ("AddObject", "ObjectColor"):
        from mgdrake.objects import drake_object  # deferred: pydrake (see above)

        return getattr(drake_object, name)
    raise AttributeError(f"module 'mgdrake.objects' has no attribute '{name}'")
