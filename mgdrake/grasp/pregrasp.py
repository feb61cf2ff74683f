"""The PreGrasp record: the one value that flows from pre-grasp proposal to reaching and lifting.

A ``PreGrasp`` is plain data with a YAML round trip (``pydrake.common.yaml``): the scene it was
made for, the palm pose ``X_WH`` with the 22 finger joints ``q`` (``HandModel.finger_joints``
order), and per object the assigned contacts (hand link name + point in that link's frame),
its energies, metrics and provenance. Dataset shards hold the same fields as arrays
(``GraspBatch``), as does a synthesis batch (``proposals.AcceptedGrasps``);
``PreGraspsFromBatch`` converts at that boundary. ``mgdrake.dataset.sources.LoadPreGraspsFrom``
reads pre-grasps from a YAML file, a directory of them or a dataset directory.
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from pydrake.all import Quaternion, RigidTransform
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from mgdrake.errors import MgdrakeError
from mgdrake.objects import ScaleArgument
from mgdrake.run_dir import AtomicWrite
from mgdrake.scene import SceneObject, TabletopScene
from mgdrake.typed_yaml import YAML_ERRORS, LoadTypedYaml, NonFiniteProblem

NUM_FINGER_JOINTS = 22


class PreGraspError(MgdrakeError, ValueError):
    """A pre-grasp record is malformed."""


@dataclass
class ObjectContacts:
    """The hand contacts assigned to one object.

    Attributes:
        links: hand link name of each contact.
        p_L: each contact point in its link's frame [m], one [x, y, z] per link.
    """

    links: list[str] = field(default_factory=list)
    p_L: list[list[float]] = field(default_factory=list)


@dataclass
class PreGrasp:
    """A hand configuration that grasps every object of a scene.

    Attributes:
        scene: the objects and their poses X_WO.
        palm_translation: p_WH, the palm frame's origin in the world [m].
        palm_quaternion_wxyz: R_WH as a unit quaternion (w, x, y, z).
        q: the 22 finger joints [rad] in ``HandModel.finger_joints`` order (J0 = J1 holds).
        contacts: per object (scene order), the assigned contacts.
        energies: energy terms of the method that made it (force_closure, total, ...).
        metrics: exact metrics (Q1, PN_mm, contact_ratio, ...).
        provenance: method, seed, model hash, code version, ... as strings.
    """

    scene: TabletopScene = field(default_factory=TabletopScene)
    palm_translation: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    palm_quaternion_wxyz: list[float] = field(default_factory=lambda: [1.0, 0.0, 0.0, 0.0])
    q: list[float] = field(default_factory=list)
    contacts: list[ObjectContacts] = field(default_factory=list)
    energies: dict[str, float] = field(default_factory=dict)
    metrics: dict[str, float] = field(default_factory=dict)
    provenance: dict[str, str] = field(default_factory=dict)

    def Validate(self) -> "PreGrasp":
        """Checks the shapes (yaml_load_typed builds defaults first, so this is not automatic).

        Returns:
            self, for chaining.

        Raises:
            PreGraspError: the shapes disagree.
        """
        if len(self.q) != NUM_FINGER_JOINTS:
            raise PreGraspError(f"q must hold {NUM_FINGER_JOINTS} finger joints, got {len(self.q)}")
        if len(self.palm_translation) != 3 or len(self.palm_quaternion_wxyz) != 4:
            raise PreGraspError("the palm pose needs a 3-vector and a (w, x, y, z) quaternion")
        if np.linalg.norm(self.palm_quaternion_wxyz) < 1e-9:
            raise PreGraspError("palm_quaternion_wxyz is zero")
        if self.contacts and len(self.contacts) != len(self.scene.objects):
            raise PreGraspError(f"{len(self.contacts)} contact sets for "
                                f"{len(self.scene.objects)} objects")
        for c in self.contacts:
            if len(c.links) != len(c.p_L) or any(len(p) != 3 for p in c.p_L):
                raise PreGraspError("each contact needs a link name and a 3-D point")
        return self

    @property
    def X_WH(self) -> RigidTransform:
        """The palm pose in the world."""
        wxyz = np.asarray(self.palm_quaternion_wxyz, float)
        return RigidTransform(Quaternion(wxyz / np.linalg.norm(wxyz)),
                              np.asarray(self.palm_translation, float))

    @property
    def finger_positions(self) -> np.ndarray:
        """q as a (22,) array."""
        return np.asarray(self.q, float)

    @property
    def object_poses(self) -> list[RigidTransform]:
        """X_WO of each object, in scene order."""
        return [o.X_WO for o in self.scene.objects]

    def to_yaml(self) -> str:
        return yaml_dump_typed(self)

    @staticmethod
    def from_yaml(text: str) -> "PreGrasp":
        return LoadTypedYaml(PreGrasp, text, error=PreGraspError, what="pre-grasp").Validate()


def HandArrays(pregrasps: list[PreGrasp]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(B, 3, 3) palm rotations R_WH, (B, 3) palm positions p_WH and (B, 22) finger joints."""
    return (np.stack([g.X_WH.rotation().matrix() for g in pregrasps]),
            np.stack([g.X_WH.translation() for g in pregrasps]),
            np.stack([g.finger_positions for g in pregrasps]))


@dataclass
class PreGraspList:
    """Several pre-grasps in one YAML file (``SavePreGrasps`` / ``LoadPreGrasps``)."""

    pregrasps: list[PreGrasp] = field(default_factory=list)


def SavePreGrasps(path: Path, pregrasps: list[PreGrasp]) -> None:
    """Writes pre-grasps to a YAML file (``AtomicWrite``: a crash leaves no half file)."""
    AtomicWrite(Path(path), yaml_dump_typed(PreGraspList(pregrasps=list(pregrasps))))


def LoadPreGrasps(path: Path) -> list[PreGrasp]:
    """Reads a file written by ``SavePreGrasps`` (or a single ``PreGrasp`` YAML)."""
    text = Path(path).read_text()
    try:
        data = yaml.safe_load(text)
        if isinstance(data, dict) and "pregrasps" in data:
            pregrasps = yaml_load_typed(schema=PreGraspList, data=text).pregrasps
        else:
            pregrasps = [yaml_load_typed(schema=PreGrasp, data=text)]
        problem = NonFiniteProblem(pregrasps, where="pregrasps")
        if problem:
            raise PreGraspError(problem)
        return [p.Validate() for p in pregrasps]
    except YAML_ERRORS as e:  # PreGraspError is a ValueError: it gets the path too
        raise PreGraspError(f"{path}: invalid pre-grasp YAML: {e}") from e


def _Pose(pose7: np.ndarray) -> tuple[list[float], list[float]]:
    return [float(v) for v in pose7[:3]], [float(v) for v in pose7[3:7]]


def PreGraspsFromBatch(batch, link_names: list[str]) -> list[PreGrasp]:
    """Converts a dataset ``GraspBatch`` into PreGrasp records.

    Args:
        batch: a ``mgdrake.dataset.store.GraspBatch``, or anything with its fields (the
            ``proposals.AcceptedGrasps`` of a synthesis batch).
        link_names: ``HandModel.link_names`` (the batch stores link indices into it).

    Returns:
        One PreGrasp per record, in batch order.
    """
    out = []
    for i in range(len(batch)):
        objects = []
        for o, name in enumerate(batch.object_names):
            t, wxyz = _Pose(batch.X_WO[i, o])
            # The batch stores each spec's mesh scale; the scene takes GetObjectSpec's.
            objects.append(SceneObject(name=name, translation=t, quaternion_wxyz=wxyz,
                                       scale=ScaleArgument(name, batch.object_scales[o])))
        t, wxyz = _Pose(batch.X_WH[i])
        contacts = [ObjectContacts(links=[link_names[k] for k in batch.contact_link[i, o]],
                                   p_L=batch.contact_p_L[i, o].tolist())
                    for o in range(batch.num_objects)]
        out.append(PreGrasp(
            scene=TabletopScene(objects=objects),
            palm_translation=t, palm_quaternion_wxyz=wxyz, q=batch.q[i].tolist(),
            contacts=contacts,
            energies={k: float(v[i]) for k, v in batch.energies.items()},
            metrics={k: float(v[i]) for k, v in batch.metrics.items()},
            provenance={k: str(v) for k, v in batch.provenance.items()}).Validate())
    return out

