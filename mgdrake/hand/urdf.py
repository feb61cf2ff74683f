"""A small URDF reader for the kinematic tree and collision primitives of the hand.

It reads exactly what the torch kinematics needs — joints (origin, axis, limits, mimic),
Drake ``<frame>`` elements, collision capsules and boxes, and Drake collision filter groups
— from the same file Drake parses, so the two can never disagree by construction.
"""

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mgdrake.errors import ModelError

_DRAKE_NS = "{http://drake.mit.edu}"


def RotationFromRpy(rpy: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw (extrinsic x-y-z) to a rotation matrix."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def _origin(elem: ET.Element | None) -> np.ndarray:
    """4x4 transform of an ``<origin>`` element (identity when absent)."""
    X = np.eye(4)
    if elem is None:
        return X
    X[:3, :3] = RotationFromRpy(np.fromstring(elem.get("rpy", "0 0 0"), sep=" "))
    X[:3, 3] = np.fromstring(elem.get("xyz", "0 0 0"), sep=" ")
    return X


@dataclass
class UrdfJoint:
    name: str
    type: str  # "revolute" | "prismatic" | "fixed"
    parent: str
    child: str
    X_PJ: np.ndarray  # joint frame in the parent link frame at q = 0
    axis: np.ndarray
    lower: float
    upper: float
    effort: float
    mimic: tuple[str, float, float] | None = None  # (leader joint, multiplier, offset)


@dataclass
class UrdfCollision:
    name: str
    link: str
    kind: str  # "capsule" | "box"
    size: np.ndarray  # capsule: (radius, length); box: full extents
    X_LG: np.ndarray


@dataclass
class UrdfModel:
    name: str
    root: str
    links: list[str]
    joints: list[UrdfJoint]  # in file order
    topological: list[UrdfJoint]  # from the root out
    frames: dict[str, tuple[str, np.ndarray]]  # frame name -> (link, X_LF)
    collisions: list[UrdfCollision]
    collision_pairs: set[frozenset[str]] = field(default_factory=set)  # unfiltered link pairs

    def joint(self, name: str) -> UrdfJoint:
        for j in self.joints:
            if j.name == name:
                return j
        raise ModelError(f"joint '{name}' is not in the URDF model '{self.name}'")


def LoadUrdf(path: Path) -> UrdfModel:
    """Parses a URDF file.

    Args:
        path: the URDF file.

    Returns:
        The kinematic tree and the unfiltered collision pairs between links (Drake collision filter group semantics).
    """
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"URDF file not found: {path}")
    try:
        robot = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise ModelError(f"cannot parse URDF {path}: {e}") from e
    links = [l.get("name") for l in robot.findall("link")]
    joints = []
    for j in robot.findall("joint"):
        limit = j.find("limit")
        axis = j.find("axis")
        mimic = j.find("mimic")
        axis_v = np.fromstring(axis.get("xyz"), sep=" ") if axis is not None else np.zeros(3)
        if np.linalg.norm(axis_v) > 0:
            axis_v = axis_v / np.linalg.norm(axis_v)
        joints.append(UrdfJoint(
            name=j.get("name"), type=j.get("type"),
            parent=j.find("parent").get("link"), child=j.find("child").get("link"),
            X_PJ=_origin(j.find("origin")), axis=axis_v,
            lower=float(limit.get("lower", 0)) if limit is not None else 0.0,
            upper=float(limit.get("upper", 0)) if limit is not None else 0.0,
            effort=float(limit.get("effort", 0)) if limit is not None else 0.0,
            mimic=(mimic.get("joint"), float(mimic.get("multiplier", 1)),
                   float(mimic.get("offset", 0))) if mimic is not None else None))
    children = {j.child for j in joints}
    roots = [l for l in links if l not in children]
    if len(roots) != 1:
        raise ModelError(f"URDF {path} must have exactly one root link, found {roots}")
    ordered, frontier = [], [roots[0]]
    while frontier:
        parent = frontier.pop(0)
        for j in joints:
            if j.parent == parent:
                ordered.append(j)
                frontier.append(j.child)
    frames = {}
    for f in robot.findall("frame"):
        X = np.eye(4)
        X[:3, :3] = RotationFromRpy(np.fromstring(f.get("rpy", "0 0 0"), sep=" "))
        X[:3, 3] = np.fromstring(f.get("xyz", "0 0 0"), sep=" ")
        frames[f.get("name")] = (f.get("link"), X)
    collisions = []
    for l in robot.findall("link"):
        for c in l.findall("collision"):
            geom = c.find("geometry")
            cap, box = geom.find(f"{_DRAKE_NS}capsule"), geom.find("box")
            if cap is not None:
                kind, size = "capsule", np.array([float(cap.get("radius")),
                                                  float(cap.get("length"))])
            elif box is not None:
                kind, size = "box", np.fromstring(box.get("size"), sep=" ")
            else:
                raise ModelError(f"{path}: link {l.get('name')} has an unsupported collision shape")
            collisions.append(UrdfCollision(c.get("name") or l.get("name"), l.get("name"), kind,
                                            size, _origin(c.find("origin"))))
    model = UrdfModel(robot.get("name"), roots[0], links, joints, ordered, frames, collisions)
    model.collision_pairs = _UnfilteredPairs(robot, model)
    return model


def _UnfilteredPairs(robot: ET.Element, model: UrdfModel) -> set[frozenset[str]]:
    """Link pairs that may collide: not adjacent and not excluded by a filter group."""
    groups = {}
    for g in robot.findall(f"{_DRAKE_NS}collision_filter_group"):
        groups[g.get("name")] = (
            {m.get("link") for m in g.findall(f"{_DRAKE_NS}member")},
            [i.get("name") for i in g.findall(f"{_DRAKE_NS}ignored_collision_filter_group")])
    excluded = set()
    for members, ignored in groups.values():
        for other in ignored:
            for a in members:
                for b in groups[other][0]:
                    excluded.add(frozenset((a, b)))
    # Drake filters bodies joined by a joint (including through massless welds it merges).
    adjacent = {frozenset((j.parent, j.child)) for j in model.joints}
    colliding = sorted({c.link for c in model.collisions}, key=model.links.index)
    return {frozenset((a, b)) for i, a in enumerate(colliding) for b in colliding[i + 1:]
            if frozenset((a, b)) not in excluded and frozenset((a, b)) not in adjacent}
