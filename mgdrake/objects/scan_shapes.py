"""Generated shapes that stand in for a user's scans: what the tests and the user-mesh
benchmark feed the pipeline (nothing downloaded).

Each is a ``trimesh.Trimesh`` in metres, made from a seed-free recipe, so every run and every
machine gets the same vertices.
"""

import numpy as np
import trimesh


def BulbMesh(*, crossed: bool = False) -> trimesh.Trimesh:
    """A light bulb 10.8 cm tall, revolved from its profile: a screw base 2.4 cm across, a
    1.2 cm neck, a round glass 6 cm across.

    Args:
        crossed: draw the glass from the top down, a profile that crosses itself (its
            surface encloses a volume but has no physical inertia).
    """
    angles = np.linspace(0.22 * np.pi, np.pi, 30)
    glass = [(0.03 * np.sin(a), 0.078 - 0.03 * np.cos(a)) for a in angles]
    glass = [g for g in glass if g[1] > 0.05]
    if crossed:
        glass = glass[::-1]
    profile = np.array([(0, 0), (0.011, 0), (0.012, 0.004), (0.012, 0.025), (0.006, 0.035),
                        (0.006, 0.048)] + glass + [(0, 0.108)])
    return trimesh.creation.revolve(profile, sections=64)


def BoxAndBallMesh(offset: float, radius: float) -> trimesh.Trimesh:
    """A 4 cm cube and a ball ``offset`` from its centre along x, as one mesh of two parts
    (overlapping, or apart)."""
    ball = trimesh.creation.icosphere(radius=radius).apply_translation([offset, 0, 0])
    return trimesh.util.concatenate([trimesh.creation.box([0.04, 0.04, 0.04]), ball])


def NoisySphereMesh(*, subdivisions: int = 6, radius: float = 0.03,
                    noise: float = 2e-4) -> trimesh.Trimesh:
    """A dense, slightly rough sphere, as a scanner gives (subdivision 6: 81920 triangles).

    The roughness is drawn from a fixed seed (0)."""
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    sphere.vertices += np.random.default_rng(0).normal(scale=noise, size=sphere.vertices.shape)
    return sphere


def UserMeshSet() -> dict[str, tuple[trimesh.Trimesh, float]]:
    """The benchmark's user meshes: name -> (mesh in metres, file units per metre)."""
    can = trimesh.creation.cylinder(radius=0.03, height=0.102, sections=48)
    return {
        "can_10cm": (can, 1.0),
        "can_10cm_in_mm": (can, 1000.0),
        "box_in_mm": (trimesh.creation.box([0.05, 0.04, 0.03]), 1000.0),
        "ring": (trimesh.creation.torus(major_radius=0.03, minor_radius=0.01), 1.0),
        "bulb": (BulbMesh(), 1.0),
        "dense_scan": (NoisySphereMesh(), 1.0),
        "overlapping_shells": (BoxAndBallMesh(0.025, 0.015), 1.0),
        "two_solids": (BoxAndBallMesh(0.05, 0.015), 1.0),
        "crossed_bulb": (BulbMesh(crossed=True), 1.0),
    }
