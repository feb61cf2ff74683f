"""The scale a user's mesh file is used at, when the user gave none.

Scans and CAD exports come in millimetres as often as in metres, and a household object is
often a little larger than the hand takes. ``UserMeshScale`` reads the file's size and
chooses a factor, saying so in a warning: a file more than ``MILLIMETRE_EXTENT`` across is
taken to be in millimetres (scaled by 1e-3), and an object then too large for the hand but
no larger than ``AUTO_RESCALE_MAX`` is scaled down to ``AUTO_SIZE``. Anything larger is a
clear error asking for ``--scale``. The factor goes into the scene (``SceneObject.scale``)
and from there into every stage's ``ObjectSpec``, so no stage sees the file at another size.
"""

from collections.abc import Callable
from pathlib import Path

import numpy as np

from mgdrake.errors import ObjectTooLargeError
from mgdrake.objects import DEFAULT_MAX_EXTENT, MESH_SUFFIXES
from mgdrake.objects.scan import LoadUserMesh

AUTO_SIZE = 0.07  # m: a user mesh too large for the hand is rescaled to this
AUTO_RESCALE_MAX = 0.20  # m: ... unless it is larger than this (then a scale is required)
# A file more than this many units across is in millimetres: no graspable object is a
# metre across, and a 2-100 mm object in millimetres reads as 2-100 "m".
MILLIMETRE_EXTENT = 1.0
MILLIMETRE = 1e-3  # m per mm
# STL files hold float32 coordinates: a box drawn 20 cm across reads as 20.000001 cm.
_FLOAT32_SLACK = 1e-6


def IsMeshPath(name: str) -> bool:
    """Whether a scene object's name is a mesh file path rather than a registry name."""
    return Path(name).suffix.lower() in MESH_SUFFIXES


def UserMeshScale(path: str, *, warn: Callable[[str], None] = print) -> float | None:
    """The factor to use a mesh file at, chosen from its size (None: as it is).

    Args:
        path: the mesh file.
        warn: called with one line for each change of scale it makes.

    Returns:
        1e-3 for a file in millimetres, times ``AUTO_SIZE / extent`` for an object larger
        than the hand takes; None when the file fits as it is.

    Raises:
        ObjectTooLargeError: the object is larger than ``AUTO_RESCALE_MAX`` (after the
            millimetre conversion), too far from hand size to rescale silently.
        MeshNotFoundError, InvalidMeshError: the file is missing or not a closed mesh.
    """
    mesh = LoadUserMesh(path)
    name = Path(path).stem
    extent = float(np.max(mesh.extents))
    scale = None
    if extent > MILLIMETRE_EXTENT:
        scale = MILLIMETRE
        warn(f"warning: '{name}' is {extent:.4g} units across, taken as millimetres "
             f"({extent * MILLIMETRE * 100:.1f} cm); use --scale to choose")
        extent *= MILLIMETRE
    if extent <= DEFAULT_MAX_EXTENT:
        return scale
    if extent > AUTO_RESCALE_MAX * (1 + _FLOAT32_SLACK):
        suggestion = (scale or 1.0) * AUTO_SIZE / extent
        raise ObjectTooLargeError(
            f"'{name}' is {extent * 100:.1f} cm across; objects must fit in the hand (max "
            f"{DEFAULT_MAX_EXTENT * 100:.1f} cm), and at {extent * 100:.0f} cm it is too far "
            f"from hand size to rescale silently: pass --scale (e.g. --scale "
            f"{suggestion:.3g} for {AUTO_SIZE * 100:.0f} cm)")
    warn(f"warning: '{name}' is {extent * 100:.1f} cm across, more than the hand takes "
         f"(max {DEFAULT_MAX_EXTENT * 100:.1f} cm); rescaling it to "
         f"{AUTO_SIZE * 100:.0f} cm across (use --scale to choose)")
    return (scale or 1.0) * AUTO_SIZE / extent
