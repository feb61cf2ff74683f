"""Tabletop scenes: which objects stand where, and a seeded sampler that places them.

A ``TabletopScene`` is plain data (object names or mesh paths, scales, poses ``X_WO``) with a
YAML round trip, so a scene can be saved, edited and replayed by any stage. The sampler puts
1-5 objects in stable resting poses on the table (z = 0), with a random yaw, at least
``min_gap`` apart, and close enough together to fit in one hand.
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from pydrake.all import Quaternion, RigidTransform, RotationMatrix
from pydrake.common.yaml import yaml_dump_typed

from mgdrake.errors import PlacementError, ScenarioError
from mgdrake.objects import GetObjectSpec, ObjectSpec
from mgdrake.objects.resting import RestingPoses
from mgdrake.objects.sdf import MeshSignedDistance
from mgdrake.typed_yaml import LoadTypedYaml

MAX_OBJECTS = 5


@dataclass
class SceneObject:
    """One object on the table.

    Attributes:
        name: a registry name (``objects/objects.yaml``) or a path to a mesh file.
        translation: p_WO, the object frame's origin (its centre of mass) in the world [m].
        quaternion_wxyz: R_WO as a unit quaternion (w, x, y, z).
        scale: an explicit scale for a user mesh; None keeps the registry's scale.
        target_size: rescale a user mesh to this largest extent [m]; None keeps its size.
    """

    name: str = ""
    translation: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    quaternion_wxyz: list[float] = field(default_factory=lambda: [1.0, 0.0, 0.0, 0.0])
    scale: float | None = None
    target_size: float | None = None

    @property
    def X_WO(self) -> RigidTransform:
        q = np.asarray(self.quaternion_wxyz, float)
        return RigidTransform(Quaternion(q / np.linalg.norm(q)), np.asarray(self.translation))

    @staticmethod
    def FromPose(name: str, X_WO: RigidTransform, **kwargs) -> "SceneObject":
        q = X_WO.rotation().ToQuaternion()
        return SceneObject(name=name, translation=X_WO.translation().tolist(),
                           quaternion_wxyz=[q.w(), q.x(), q.y(), q.z()], **kwargs)

    def Spec(self) -> ObjectSpec:
        return GetObjectSpec(self.name, scale=self.scale, target_size=self.target_size)


@dataclass
class TabletopScene:
    """Objects on a table whose top is the plane z = 0.

    Attributes:
        objects: the objects, each with its pose.
        seed: the sampler seed that produced the scene (provenance; None if hand-made).
    """

    objects: list[SceneObject] = field(default_factory=list)
    seed: int | None = None

    def Specs(self) -> list[ObjectSpec]:
        return [o.Spec() for o in self.objects]

    def InstanceNames(self) -> list[str]:
        """Unique model-instance names: ``cube``, ``cube_1``, ... for repeated objects."""
        names, seen = [], {}
        for spec in self.Specs():
            count = seen.get(spec.name, 0)
            seen[spec.name] = count + 1
            names.append(spec.name if count == 0 else f"{spec.name}_{count}")
        return names

    def SamePlacement(self, other: "TabletopScene", *, tolerance: float = 1e-6) -> bool:
        """Whether ``other`` holds the same objects (names and sizes) at the same poses,
        to ``tolerance`` (m, and rad of rotation); the seed does not count."""
        specs, other_specs = self.Specs(), other.Specs()
        if [s.name for s in specs] != [s.name for s in other_specs]:
            return False
        for a, b, spec_a, spec_b in zip(self.objects, other.objects, specs, other_specs):
            X_AB = a.X_WO.InvertAndCompose(b.X_WO)
            if (abs(spec_a.scale - spec_b.scale) > tolerance
                    or np.linalg.norm(X_AB.translation()) > tolerance
                    or X_AB.rotation().ToAngleAxis().angle() > tolerance):
                return False
        return True

    def to_yaml(self) -> str:
        return yaml_dump_typed(self)

    @staticmethod
    def from_yaml(text: str) -> "TabletopScene":
        return LoadTypedYaml(TabletopScene, text, error=ScenarioError, what="scene")

    def Save(self, path: Path) -> None:
        Path(path).write_text(self.to_yaml())

    @staticmethod
    def Load(path: Path) -> "TabletopScene":
        return TabletopScene.from_yaml(Path(path).read_text())


def _Footprint(mesh: trimesh.Trimesh, X_WO: np.ndarray) -> trimesh.Trimesh:
    return mesh.copy().apply_transform(X_WO)


def SampleTabletopScene(objects: list[str], *, seed: int, min_gap: float = 0.005,
                        max_spread: float = 0.15, workspace_radius: float = 0.0375,
                        min_pose_probability: float = 0.02,
                        max_attempts: int = 1000,
                        scales: list[float | None] | None = None,
                        target_sizes: list[float | None] | None = None) -> TabletopScene:
    """Places objects on the table at random, reproducibly.

    Each object takes one of its resting poses (``trimesh`` stable poses that a short Drake
    drop confirms, weighted by probability; see ``mgdrake.objects.resting``) and a uniform
    random yaw. The first object's centre
    lies within ``workspace_radius`` of the origin in x and y (the release's U(+-3.75 cm));
    the others anywhere that keeps every pair at least ``min_gap`` apart and the whole group
    within a circle of diameter ``max_spread``, found by rejection sampling.

    Args:
        objects: 1-5 registry names or mesh paths.
        seed: the random seed; the same seed gives the same scene.
        min_gap: smallest allowed surface distance between two objects [m].
        max_spread: largest allowed diameter of the group's footprint [m] (fits one hand).
        workspace_radius: half-width of the square in which the first object's centre lies.
        min_pose_probability: resting poses less likely than this are not used.
        max_attempts: placements tried before giving up (rejection sampling of three or more
            objects in one hand's span needs several hundred for some seeds).
        scales: per object, an explicit scale (None: the registry's or the file's size).
        target_sizes: per object, a largest extent to rescale a mesh to [m] (None: as is).

    Returns:
        The scene.

    Raises:
        PlacementError: no placement satisfied the constraints within ``max_attempts``.
    """
    if not 1 <= len(objects) <= MAX_OBJECTS:
        raise PlacementError(f"a scene holds 1 to {MAX_OBJECTS} objects, got {len(objects)}")
    scales = list(scales) if scales is not None else [None] * len(objects)
    target_sizes = list(target_sizes) if target_sizes is not None else [None] * len(objects)
    if not len(scales) == len(target_sizes) == len(objects):
        raise PlacementError("scales and target_sizes need one entry per object")
    specs = [GetObjectSpec(name, scale=s, target_size=t)
             for name, s, t in zip(objects, scales, target_sizes)]
    largest = max(specs, key=lambda s: s.extent)
    if largest.extent > max_spread:
        raise PlacementError(f"'{largest.name}' is {largest.extent * 100:.1f} cm across, more "
                             f"than the {max_spread * 100:.1f} cm a scene may spread")
    rng = np.random.default_rng(seed)
    meshes = [s.LoadMesh() for s in specs]
    samples = [m.sample(512, seed=int(rng.integers(2**31))) for m in meshes]
    for _ in range(max_attempts):
        placed, poses = [], []
        for i, spec in enumerate(specs):
            transforms, probs = RestingPoses(spec, min_probability=min_pose_probability)
            X_TO = transforms[rng.choice(len(probs), p=probs)]
            yaw = rng.uniform(-np.pi, np.pi)
            X = RigidTransform(RotationMatrix.MakeZRotation(yaw)).GetAsMatrix4() @ X_TO
            if i == 0:
                xy = rng.uniform(-workspace_radius, workspace_radius, 2)
            else:
                xy = rng.uniform(-max_spread / 2, max_spread / 2, 2)
            X[:2, 3] += xy
            placed.append(_Footprint(meshes[i], X))
            poses.append(X)
        if _Acceptable(placed, poses, samples, min_gap, max_spread):
            return TabletopScene(objects=[
                SceneObject.FromPose(name, RigidTransform(X), scale=s, target_size=t)
                for name, X, s, t in zip(objects, poses, scales, target_sizes)],
                seed=seed)
    raise PlacementError(
        f"could not place {objects} with gaps >= {min_gap * 1000:.0f} mm within a "
        f"{max_spread * 100:.0f} cm circle in {max_attempts} attempts (seed {seed}); use fewer "
        f"or smaller objects, a smaller min_gap or a larger max_spread")


def _Acceptable(placed, poses, samples, min_gap: float, max_spread: float) -> bool:
    xy = np.vstack([m.vertices[:, :2] for m in placed])
    centre = (xy.max(0) + xy.min(0)) / 2
    if 2 * np.linalg.norm(xy - centre, axis=1).max() > max_spread:
        return False
    for i in range(len(placed)):
        for j in range(i + 1, len(placed)):
            if np.linalg.norm(poses[i][:2, 3] - poses[j][:2, 3]) > max_spread:
                return False
            p_j = samples[j] @ poses[j][:3, :3].T + poses[j][:3, 3]
            p_i = samples[i] @ poses[i][:3, :3].T + poses[i][:3, 3]
            if min(MeshSignedDistance(placed[i], p_j).min(),
                   MeshSignedDistance(placed[j], p_i).min()) < min_gap:
                return False
    return True
