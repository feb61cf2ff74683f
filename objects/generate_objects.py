"""Generates the object library: meshes, convex pieces and the registry under objects/.

Run from the repository root::

    .venv/bin/python objects/generate_objects.py [--only duck,pear] [--check]

Every object is built from parametric solids, surfaces of revolution and boolean
unions/differences (manifold3d, which guarantees watertight results), scaled so that its
volume hits a target while its largest extent stays hand-sized, recentred at its centre of
mass, and decomposed into convex pieces with CoACD (fixed seed). The pieces an object rests
on in its upright pose (the identity orientation, which is a stable resting pose for every
object) are quartered, so that Drake's point contact, which gives one contact point per
pair of geometries, supports it at several points. The whole process is deterministic, so
re-running it reproduces the committed files.

Objects follow the MultiGrasp paper's set in spirit: eight training objects (bulb, camera,
cube, cylinder, duck, knob, mouse, pear) and four out-of-domain objects (bottle,
controller, train, strawberry). Shapes are modelled in centimetres and written in metres.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import manifold3d
import numpy as np
import trimesh
from scipy.interpolate import CubicSpline

from mgdrake.objects.decompose import ConvexDecomposition, SplitSupportPieces
from mgdrake.objects.mesh import CentreAtCom, ObjText, WriteObj

OBJECTS_DIR = Path(__file__).resolve().parent

Manifold = manifold3d.Manifold
CM = 0.01  # m per cm: shapes are modelled in centimetres.

# Segment counts: enough for smooth-looking contact surfaces, few enough that each mesh
# stays in the 1k-6k triangle range and Drake loads it quickly.
SEGMENTS = 48
SPHERE_SEGMENTS = 40


# --------------------------------------------------------------------------------------
# Solid-modelling helpers (all in centimetres).
# --------------------------------------------------------------------------------------


def ToManifold(mesh: trimesh.Trimesh) -> Manifold:
    """Converts a watertight trimesh to a manifold3d solid.

    Args:
        mesh: A watertight mesh.

    Returns:
        The solid.
    """
    return Manifold(
        manifold3d.Mesh(
            vert_properties=np.asarray(mesh.vertices, dtype=np.float32),
            tri_verts=np.asarray(mesh.faces, dtype=np.uint32),
        )
    )


def ToTrimesh(solid: Manifold) -> trimesh.Trimesh:
    """Converts a manifold3d solid to a trimesh.

    Args:
        solid: The solid.

    Returns:
        The watertight triangle mesh.
    """
    mesh = solid.to_mesh()
    return trimesh.Trimesh(
        vertices=np.asarray(mesh.vert_properties[:, :3], dtype=float),
        faces=np.asarray(mesh.tri_verts, dtype=np.int64),
        # Manifold's output is already a clean manifold; merging could only break it.
        process=False,
    )


def Revolve(profile: Sequence[Sequence[float]], *, sections: int = SEGMENTS) -> Manifold:
    """Revolves a (radius, height) profile about the z axis.

    Args:
        profile: Points from the axis (radius 0) at the bottom to the axis at the top.
        sections: The number of angular sections.

    Returns:
        The solid of revolution.
    """
    points = np.asarray(profile, dtype=float)
    if points[0, 0] != 0.0 or points[-1, 0] != 0.0:
        raise ValueError("a revolve profile must start and end on the axis")
    return ToManifold(trimesh.creation.revolve(points, sections=sections))


def SmoothProfile(control: Sequence[Sequence[float]], *, samples: int) -> np.ndarray:
    """Interpolates a smooth (radius, height) profile through control points.

    Args:
        control: Control points ordered from bottom to top.
        samples: The number of points in the returned profile.

    Returns:
        A (samples, 2) array from the first to the last control point (exactly); radii
        are clipped to be non-negative.
    """
    control = np.asarray(control, dtype=float)
    # Parametrise by chord length so dense control regions do not overshoot.
    t = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(control, axis=0), axis=1))])
    spline = CubicSpline(t, control, bc_type="natural")
    points = spline(np.linspace(0.0, t[-1], samples))
    points[:, 0] = np.clip(points[:, 0], 0.0, None)
    points[0], points[-1] = control[0], control[-1]
    return points


def Ellipsoid(semi_axes: Sequence[float], center: Sequence[float] = (0, 0, 0)) -> Manifold:
    """Returns an axis-aligned ellipsoid.

    Args:
        semi_axes: The semi-axes along x, y, z.
        center: The centre.

    Returns:
        The solid.
    """
    return Manifold.sphere(1.0, SPHERE_SEGMENTS).scale(tuple(semi_axes)).translate(tuple(center))


def Box(low: Sequence[float], high: Sequence[float]) -> Manifold:
    """Returns the axis-aligned box between two corners."""
    low, high = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    return Manifold.cube(tuple(high - low)).translate(tuple(low))


def RoundedBox(
    size: Sequence[float], radius: float, center: Sequence[float] = (0, 0, 0), *, segments: int = 24
) -> Manifold:
    """Returns a box with all edges rounded (the hull of eight corner spheres).

    Args:
        size: The outer size along x, y, z.
        radius: The edge radius.
        center: The centre.
        segments: The number of segments around each corner sphere.

    Returns:
        The solid; its faces stay flat between the rounded edges.
    """
    half = np.asarray(size, dtype=float) / 2 - radius
    corners = [
        Manifold.sphere(radius, segments).translate(tuple(half * np.array(signs)))
        for signs in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3)
    ]
    return Manifold.batch_hull(corners).translate(tuple(center))


def CylinderAlong(
    axis: str, *, radius: float, length: float, center: Sequence[float], segments: int = SEGMENTS
) -> Manifold:
    """Returns a cylinder along a coordinate axis, centred at ``center``.

    Args:
        axis: ``"x"``, ``"y"`` or ``"z"``.
        radius: The radius.
        length: The length along the axis.
        center: The centre.
        segments: The number of sides.

    Returns:
        The solid.
    """
    solid = Manifold.cylinder(length, radius, radius, segments, True)
    rotation = {"x": (0, 90, 0), "y": (90, 0, 0), "z": (0, 0, 0)}[axis]
    return solid.rotate(rotation).translate(tuple(center))


def Union(*solids: Manifold) -> Manifold:
    """Returns the boolean union of solids."""
    result = solids[0]
    for solid in solids[1:]:
        result = result + solid
    return result


def FlatBottom(solid: Manifold, z: float) -> Manifold:
    """Cuts a solid flat at height ``z``, keeping the part above."""
    return solid.trim_by_plane((0.0, 0.0, 1.0), z)


# --------------------------------------------------------------------------------------
# The objects. Each builder returns a solid in centimetres, z up, resting pose upright.
# --------------------------------------------------------------------------------------


def Bulb() -> Manifold:
    """A light bulb: glass sphere, tapered neck and a threaded screw base on a flat eyelet."""
    radius, neck_top = 3.0, 3.6
    centre = neck_top + radius * np.sin(np.radians(45))
    profile = [(0.0, 0.0), (1.0, 0.0), (1.2, 0.25), (1.25, 0.5)]
    # Screw thread as stacked rings: crests and valleys alternate every 0.2 cm.
    for i, z in enumerate(np.arange(0.6, 2.4, 0.2)):
        profile.append((1.42 if i % 2 == 0 else 1.3, z))
    profile += [(1.35, 2.45), (1.45, 2.6)]
    # The neck flares smoothly into the glass sphere, joining it 45 degrees below the equator.
    for s in np.linspace(0.0, 1.0, 6)[1:]:
        r_join, z_join = radius * np.cos(np.radians(45)), centre - radius * np.sin(np.radians(45))
        profile.append((1.45 + (r_join - 1.45) * s**1.6, 2.6 + (z_join - 2.6) * s))
    for angle in np.linspace(-45, 90, 19)[1:]:
        theta = np.radians(angle)
        profile.append((radius * np.cos(theta), centre + radius * np.sin(theta)))
    profile[-1] = (0.0, centre + radius)
    return Revolve(profile, sections=48)


def Camera() -> Manifold:
    """A compact camera: rounded body, lens barrel with a recessed glass, viewfinder, button."""
    width, depth, height = 6.4, 2.6, 3.7
    body = RoundedBox((width, depth, height), 0.4, (0, 0, height / 2))
    barrel = CylinderAlong("y", radius=1.35, length=1.6, center=(0.5, -depth / 2 - 0.6, 1.75))
    ring = CylinderAlong("y", radius=1.5, length=0.35, center=(0.5, -depth / 2 - 1.25, 1.75))
    glass = CylinderAlong("y", radius=1.0, length=0.4, center=(0.5, -depth / 2 - 1.45, 1.75))
    viewfinder = RoundedBox((1.8, 1.6, 1.0), 0.2, (-1.9, 0.2, height + 0.25))
    button = CylinderAlong(
        "z", radius=0.4, length=0.5, center=(2.2, 0.0, height + 0.1), segments=24
    )
    grip = CylinderAlong(
        "z", radius=0.5, length=height - 0.9, center=(-2.6, -depth / 2, height / 2)
    )
    return Union(body, barrel, ring, viewfinder, button, grip) - glass


def Cube() -> Manifold:
    """A cube with slightly rounded edges (sharp edges make brittle point contacts)."""
    side = 4.1
    return RoundedBox((side, side, side), 0.3, (0, 0, side / 2), segments=40)


def Cylinder() -> Manifold:
    """An upright cylinder with filleted rims."""
    radius, height, fillet = 2.0, 5.2, 0.25
    profile = [(0.0, 0.0)]
    for z0, sign in ((0.0, 1), (height, -1)):
        angles = np.linspace(-90, 0, 7) if sign > 0 else np.linspace(0, 90, 7)
        for angle in angles:
            centre_z = z0 + sign * fillet
            profile.append(
                (
                    radius - fillet + fillet * np.cos(np.radians(angle)),
                    centre_z + fillet * np.sin(np.radians(angle)),
                )
            )
    profile.append((0.0, height))
    return Revolve(profile, sections=48)


def Duck() -> Manifold:
    """A rubber duck: ellipsoid body with a flat bottom, raised tail, round head, flat beak."""
    body = Ellipsoid((3.0, 2.2, 1.75), (0.0, 0.0, 1.75))
    # Tilted up at the back; rotated before it is moved so it turns about its own centre.
    tail = Ellipsoid((1.0, 0.9, 0.55)).rotate((0, 30, 0)).translate((-2.55, 0.0, 2.75))
    neck = Ellipsoid((1.05, 1.05, 1.0), (1.45, 0.0, 3.0))
    head = Ellipsoid((1.35, 1.3, 1.3), (1.65, 0.0, 4.0))
    beak = Ellipsoid((0.85, 0.6, 0.22), (2.95, 0.0, 3.75))
    return FlatBottom(Union(body, tail, neck, head, beak), 0.35)


def Knob() -> Manifold:
    """A door knob: flat rosette, stem, and a rounded knob head."""
    control = [
        (0.0, 0.0), (2.3, 0.0), (2.4, 0.1), (2.35, 0.35), (1.9, 0.55), (1.1, 0.7),
        (0.95, 1.0), (0.95, 1.7), (1.3, 2.0), (2.3, 2.4), (2.85, 3.0), (2.9, 3.6),
        (2.6, 4.2), (1.7, 4.6), (0.0, 4.75),
    ]
    # Keep the base flat: the axis point is joined to the smoothed rim by a straight line.
    profile = np.vstack([[[0.0, 0.0]], SmoothProfile(control[1:], samples=36)])
    return Revolve(profile, sections=48)


def Superellipsoid(
    semi_axes: Sequence[float], exponent: float, *, subdivisions: int = 4
) -> Manifold:
    """Returns a superellipsoid |x/a|^n + |y/b|^n + |z/c|^n = 1 (a rounded box for n > 2).

    Args:
        semi_axes: The semi-axes (a, b, c).
        exponent: The exponent n; 2 is an ellipsoid, larger values are boxier.
        subdivisions: Icosphere subdivisions of the underlying triangulation.

    Returns:
        The solid, centred at the origin.
    """
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    directions = sphere.vertices / np.linalg.norm(sphere.vertices, axis=1, keepdims=True)
    # Push each direction out to where its ray meets the unit superellipsoid.
    radius = np.sum(np.abs(directions) ** exponent, axis=1) ** (-1.0 / exponent)
    sphere.vertices = directions * radius[:, None] * np.asarray(semi_axes, dtype=float)
    return ToManifold(sphere)


def Mouse() -> Manifold:
    """A computer mouse: a domed, tapered body with a flat bottom and a scroll wheel."""
    half_length = 3.6
    body = FlatBottom(Superellipsoid((half_length, 2.05, 2.4), 2.6), -0.7)

    # Narrow and lower the front (+x) so the palm rest sits at the back.
    def Taper(point: Sequence[float]) -> tuple[float, float, float]:
        x, y, z = point
        u = x / half_length
        return (x, y * (1.0 - 0.1 * u), -0.7 + (z + 0.7) * (1.0 - 0.22 * max(u, 0.0)))

    body = body.warp(Taper).translate((0.0, 0.0, 0.7))
    slot = Box((1.0, -0.3, 1.6), (2.5, 0.3, 3.5))
    wheel = CylinderAlong("y", radius=0.5, length=0.4, center=(1.75, 0.0, 2.05), segments=24)
    return (body - slot) + wheel


def Pear() -> Manifold:
    """A pear: revolved pear profile with a flat base and a short tilted stem."""
    control = [
        (0.0, 0.0), (1.1, 0.0), (2.05, 0.45), (2.55, 1.3), (2.6, 2.2), (2.35, 3.1),
        (1.85, 3.9), (1.45, 4.7), (1.3, 5.4), (1.05, 6.0), (0.55, 6.4), (0.0, 6.5),
    ]
    # A flat base disc (a straight line from the axis to the first rim point), then the
    # smoothed pear outline.
    profile = np.vstack([[[0.0, 0.0]], SmoothProfile(control[1:], samples=36)])
    body = Revolve(profile, sections=48)
    stem = CylinderAlong("z", radius=0.16, length=1.0, center=(0.0, 0.0, 0.5), segments=12)
    stem = stem.rotate((15, 0, 0)).translate((0.0, 0.0, 6.25))
    return body + stem


def Bottle() -> Manifold:
    """A bottle: cylindrical body on a chamfered base, shoulder, neck, lip and cap."""
    profile = [
        (0.0, 0.0), (1.7, 0.0), (1.85, 0.15), (1.88, 0.4), (1.88, 4.3),
        (1.8, 4.75), (1.55, 5.2), (1.15, 5.6), (0.8, 5.9), (0.7, 6.2), (0.7, 6.55),
        (0.82, 6.6), (0.82, 6.72), (0.72, 6.78), (0.76, 6.85), (0.76, 7.55), (0.7, 7.62),
        (0.0, 7.62),
    ]
    return Revolve(profile, sections=48)


def Controller() -> Manifold:
    """A game controller: a flat rounded body with two grip lobes, sticks and buttons."""
    body = Manifold.batch_hull(
        [Ellipsoid((2.3, 1.7, 0.95), (x, 0.0, 0.0)) for x in (-1.5, 1.5)]
    )
    grips = [
        Ellipsoid((1.15, 2.0, 1.15)).rotate((0, 0, sign * 28)).translate((sign * 2.75, -1.35, -0.3))
        for sign in (-1, 1)
    ]
    sticks = [
        CylinderAlong("z", radius=0.42, length=0.7, center=(sign * 1.0, -0.75, 0.85), segments=20)
        for sign in (-1, 1)
    ]
    dpad = Union(
        Box((-3.05, -0.2, 0.6), (-2.05, 0.2, 0.95)), Box((-2.75, -0.5, 0.6), (-2.35, 0.5, 0.95))
    )
    buttons = [
        Manifold.sphere(0.2, 16).translate((2.55 + dx, dy, 0.8))
        for dx, dy in ((0.45, 0.0), (-0.45, 0.0), (0.0, 0.45), (0.0, -0.45))
    ]
    solid = Union(body, *grips, *sticks, dpad, *buttons)
    # A flat underside through both grips lets it lie face-up stably.
    return FlatBottom(solid, -1.0).translate((0.0, 0.0, 1.0))


def Train() -> Manifold:
    """A toy steam locomotive: chassis, boiler, cabin with roof, chimney and six wheels."""
    chassis = Box((-3.3, -1.0, 0.55), (3.3, 1.0, 1.05))
    boiler = CylinderAlong("x", radius=0.95, length=4.4, center=(1.0, 0.0, 1.9))
    smokebox = CylinderAlong("x", radius=1.0, length=0.3, center=(3.15, 0.0, 1.9))
    cabin = Box((-3.2, -1.05, 1.05), (-1.0, 1.05, 3.2))
    roof = Box((-3.4, -1.2, 3.2), (-0.85, 1.2, 3.45))
    window = Box((-2.7, -1.3, 2.1), (-1.5, 1.3, 2.85))
    chimney = Revolve(
        [(0.0, 0.0), (0.35, 0.0), (0.35, 0.7), (0.55, 1.1), (0.55, 1.25), (0.0, 1.25)],
        sections=20,
    )
    chimney = chimney.translate((2.4, 0.0, 2.6))
    wheels = [
        CylinderAlong("y", radius=0.7, length=0.35, center=(x, side * 1.05, 0.7), segments=28)
        for x in (-2.1, 0.1, 2.3)
        for side in (-1, 1)
    ]
    return Union(chassis, boiler, smokebox, cabin - window, roof, chimney, *wheels)


def Strawberry() -> Manifold:
    """A strawberry standing on its star-shaped calyx, tip up, like on a market stall.

    Standing on the calyx makes the upright pose stable; a tip-down berry would topple.
    """
    height = 4.9
    control = [
        (0.0, 0.0), (0.25, 0.1), (0.65, 0.5), (1.1, 1.1), (1.6, 1.9), (2.0, 2.75),
        (2.25, 3.5), (2.25, 4.1), (1.9, 4.6), (1.25, height),
    ]
    # The spline runs from the tip to the calyx rim; a straight segment closes the flat
    # calyx end (a spline through the axis point would bulge past it).
    profile = np.vstack([SmoothProfile(control, samples=34), [[0.0, height]]])
    berry = Revolve(profile, sections=48)

    # Six shallow lobes around the berry give it a less perfect, fruit-like cross section.
    def Lobes(point: Sequence[float]) -> tuple[float, float, float]:
        x, y, z = point
        factor = 1.0 + 0.035 * np.cos(6 * np.arctan2(y, x)) * np.sin(np.pi * min(z / height, 1.0))
        return (x * factor, y * factor, z)

    berry = berry.warp(Lobes)
    star = []
    for k in range(14):
        # Offset from the berry's meridians: a star corner exactly on a mesh edge makes the
        # union emit near-duplicate vertices that break watertightness once written.
        angle = np.pi * k / 7 + 0.11
        r = 2.1 if k % 2 == 0 else 0.9
        star.append((r * np.cos(angle), r * np.sin(angle)))
    calyx = Manifold.extrude(manifold3d.CrossSection([star]), 0.3)
    calyx = calyx.translate((0.0, 0.0, height - 0.05))
    # Flip so the calyx is the base.
    return Union(berry, calyx).rotate((180, 0, 0)).translate((0.0, 0.0, height + 0.25))


@dataclass(frozen=True)
class ObjectRecipe:
    """How to make one library object.

    Attributes:
        name: The registry name.
        build: Returns the solid in centimetres.
        split: ``"train"`` or ``"ood"``.
        volume: The target volume, cm^3.
        max_extent: The largest extent allowed, cm.
        max_pieces: The most CoACD pieces, before the resting pieces are quartered.
    """

    name: str
    build: Callable[[], Manifold]
    split: str
    volume: float
    max_extent: float = 8.0
    max_pieces: int = 12


RECIPES = (
    ObjectRecipe("bulb", Bulb, "train", 65.0),
    # Fewer CoACD pieces for the objects whose resting pieces get quartered, to stay at
    # about a dozen pieces in all.
    ObjectRecipe("camera", Camera, "train", 70.0, max_pieces=4),
    ObjectRecipe("cube", Cube, "train", 65.0),
    ObjectRecipe("cylinder", Cylinder, "train", 65.0),
    ObjectRecipe("duck", Duck, "train", 62.0, max_pieces=9),
    ObjectRecipe("knob", Knob, "train", 62.0),
    ObjectRecipe("mouse", Mouse, "train", 60.0),
    ObjectRecipe("pear", Pear, "train", 65.0),
    ObjectRecipe("bottle", Bottle, "ood", 60.0),
    ObjectRecipe("controller", Controller, "ood", 60.0, max_extent=9.5),
    ObjectRecipe("train", Train, "ood", 34.0),
    ObjectRecipe("strawberry", Strawberry, "ood", 60.0),
)

DENSITY = 500.0  # kg/m^3: light plastic or hollow rubber.
FRICTION = 0.9
MIN_EXTENT = 4.0  # cm
DECOMPOSITION = {"threshold": 0.04, "seed": 0}
MAX_TOTAL_PIECES = 14
FACE_RANGE = (300, 6000)


def BuildMesh(recipe: ObjectRecipe) -> trimesh.Trimesh:
    """Builds an object at its final size, in metres, with its origin at the centre of mass.

    Args:
        recipe: The object.

    Returns:
        The watertight mesh.

    Raises:
        RuntimeError: The object misses its size or volume targets.
    """
    mesh = ToTrimesh(recipe.build())
    if not mesh.is_volume:
        raise RuntimeError(f"{recipe.name}: the boolean result is not a closed volume")
    # Uniform scaling changes the volume by the cube of the factor.
    factor = (recipe.volume / mesh.volume) ** (1.0 / 3.0)
    mesh.apply_scale(factor * CM)
    extent_cm = float(np.max(mesh.extents)) / CM
    if not MIN_EXTENT <= extent_cm <= recipe.max_extent:
        raise RuntimeError(
            f"{recipe.name}: {extent_cm:.2f} cm across at {recipe.volume} cm^3, outside "
            f"[{MIN_EXTENT}, {recipe.max_extent}] cm; adjust the shape's proportions"
        )
    if not FACE_RANGE[0] <= len(mesh.faces) <= FACE_RANGE[1]:
        raise RuntimeError(f"{recipe.name}: {len(mesh.faces)} faces, outside {FACE_RANGE}")
    mesh = CentreAtCom(mesh)
    # Loading merges vertices closer than trimesh's tolerance; make sure the written file
    # will still be watertight, not just the in-memory mesh.
    text = ObjText(mesh)
    reloaded = trimesh.load(trimesh.util.wrap_as_stream(text), file_type="obj", force="mesh")
    if not reloaded.is_volume or len(reloaded.faces) != len(mesh.faces):
        raise RuntimeError(f"{recipe.name}: the mesh is not watertight once written to OBJ")
    return mesh


def Decompose(recipe: ObjectRecipe, mesh: trimesh.Trimesh) -> list[trimesh.Trimesh]:
    """Splits an object into convex collision pieces.

    Args:
        recipe: The object.
        mesh: Its final mesh.

    Returns:
        The convex pieces, in the mesh's frame.

    Raises:
        RuntimeError: There are too many pieces.
    """
    pieces = ConvexDecomposition(mesh, max_pieces=recipe.max_pieces, **DECOMPOSITION)
    # The identity orientation is the resting pose: give point contact several support
    # points there (see SplitSupportPieces).
    pieces = SplitSupportPieces(pieces, support_z=float(mesh.bounds[0, 2]))
    if len(pieces) > MAX_TOTAL_PIECES:
        raise RuntimeError(f"{recipe.name}: {len(pieces)} convex pieces; lower its max_pieces")
    return pieces


def WriteObject(
    recipe: ObjectRecipe, mesh: trimesh.Trimesh, pieces: Sequence[trimesh.Trimesh]
) -> dict:
    """Writes an object's files, replacing any previous ones.

    Args:
        recipe: The object.
        mesh: Its final mesh.
        pieces: Its convex pieces.

    Returns:
        Its registry entry.
    """
    folder = OBJECTS_DIR / recipe.name
    shutil.rmtree(folder, ignore_errors=True)
    WriteObj(mesh, folder / "visual.obj")
    collision = []
    for index, piece in enumerate(pieces):
        relative = f"{recipe.name}/collision/piece_{index:03d}.obj"
        WriteObj(piece, OBJECTS_DIR / relative)
        collision.append(relative)
    return {
        "name": recipe.name,
        "mesh": f"{recipe.name}/visual.obj",
        "collision": collision,
        "scale": 1.0,
        "density": DENSITY,
        "mass": None,
        "friction": FRICTION,
        "split": recipe.split,
    }


def FormatRegistry(entries: Sequence[dict]) -> str:
    """Formats registry entries as the commented YAML file, one object per block."""
    lines = [
        "# Object registry: generated by objects/generate_objects.py; paths are relative to "
        "this file.",
        "# density is in kg/m^3; mass (kg) = density * volume unless `mass` is given.",
        "objects:",
    ]
    for entry in entries:
        mass = "null" if entry["mass"] is None else repr(float(entry["mass"]))
        lines += [
            f"  - name: {entry['name']}",
            f"    mesh: {entry['mesh']}",
            f"    collision: [{', '.join(entry['collision'])}]",
            f"    scale: {entry['scale']!r}",
            f"    density: {entry['density']!r}",
            f"    mass: {mass}",
            f"    friction: {entry['friction']!r}",
            f"    split: {entry['split']}",
        ]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Builds the library and prints a summary table.

    Args:
        argv: Command-line arguments (defaults to ``sys.argv[1:]``).

    Returns:
        The process exit code.
    """
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--only", help="comma-separated names to rebuild (others are kept)")
    parser.add_argument(
        "--check", action="store_true", help="build meshes and report sizes without writing"
    )
    args = parser.parse_args(argv)
    names = set(args.only.split(",")) if args.only else {recipe.name for recipe in RECIPES}
    unknown = names - {recipe.name for recipe in RECIPES}
    if unknown:
        parser.error(f"unknown objects: {', '.join(sorted(unknown))}")

    registry_path = OBJECTS_DIR / "objects.yaml"
    previous: dict[str, dict] = {}
    if args.only and registry_path.is_file():
        import yaml

        previous = {e["name"]: e for e in yaml.safe_load(registry_path.read_text())["objects"]}

    start = time.perf_counter()
    print(f"{'object':<11} {'split':<5} {'extent cm':>9} {'volume cm3':>10} {'mass g':>7} "
          f"{'pieces':>6} {'faces':>6} {'time s':>6}")
    built: dict[str, tuple[trimesh.Trimesh, list[trimesh.Trimesh]]] = {}
    for recipe in RECIPES:
        if recipe.name not in names:
            continue
        tic = time.perf_counter()
        mesh = BuildMesh(recipe)
        pieces = [] if args.check else Decompose(recipe, mesh)
        built[recipe.name] = (mesh, pieces)
        print(
            f"{recipe.name:<11} {recipe.split:<5} {np.max(mesh.extents) / CM:9.2f} "
            f"{mesh.volume / CM**3:10.1f} {DENSITY * mesh.volume * 1e3:7.1f} {len(pieces):6d} "
            f"{len(mesh.faces):6d} {time.perf_counter() - tic:6.1f}"
        )
    if not args.check:
        # Files are written only once every object has been built, so a failure leaves the
        # library and its registry consistent.
        entries = [
            WriteObject(recipe, *built[recipe.name])
            if recipe.name in built
            else previous[recipe.name]
            for recipe in RECIPES
        ]
        registry_path.write_text(FormatRegistry(entries))
    print(f"done in {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
