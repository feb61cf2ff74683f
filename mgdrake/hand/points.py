"""Point sets on the hand's links, in link frames.

Surface points and collision spheres are derived from the URDF's collision capsules and
boxes; keypoints and contact candidates come from ``hand_points.yaml``. Everything here is
numpy: ``HandModel`` moves the results to torch once.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from mgdrake.errors import ModelError
from mgdrake.hand.urdf import UrdfCollision


@dataclass
class LinkPoints:
    """Points attached to links: ``link[i]`` carries ``p_L[i]`` (and optionally a normal)."""

    link: list[str]
    p_L: np.ndarray  # (N, 3)
    n_L: np.ndarray | None = None  # (N, 3) unit outward normals
    radius: np.ndarray | None = None  # (N,) sphere radii
    on_capsule: np.ndarray | None = None  # (N,) bool: a sphere of a capsule's exact cover

    def __len__(self) -> int:
        return len(self.link)


def _Apply(X: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ X[:3, :3].T + X[:3, 3]


def SurfacePoints(collisions: list[UrdfCollision], *, spacing: float = 0.008) -> LinkPoints:
    """Points on the surfaces of the collision primitives, about ``spacing`` apart.

    Capsules get rings along the cylinder plus two points on each cap; boxes get a grid on
    each face. Used for exact-ish penetration checks, not in the optimisation hot path.
    """
    links, pts, normals = [], [], []
    for c in collisions:
        if c.kind == "capsule":
            r, length = c.size
            n_ax = max(2, int(np.ceil(length / spacing)) + 1)
            n_ar = max(6, int(np.ceil(2 * np.pi * r / spacing)))
            z = np.linspace(-length / 2, length / 2, n_ax)
            a = np.linspace(0, 2 * np.pi, n_ar, endpoint=False)
            zz, aa = np.meshgrid(z, a, indexing="ij")
            n = np.stack([np.cos(aa), np.sin(aa), np.zeros_like(aa)], -1).reshape(-1, 3)
            p = n * r + np.stack([np.zeros_like(zz), np.zeros_like(zz), zz], -1).reshape(-1, 3)
            caps_n = np.array([[0, 0, 1.0], [0, 0, -1.0]])
            caps_p = caps_n * (length / 2 + r)
            p, n = np.vstack([p, caps_p]), np.vstack([n, caps_n])
        else:
            half = c.size / 2
            p_list, n_list = [], []
            for axis in range(3):
                others = [i for i in range(3) if i != axis]
                g = [np.linspace(-half[i], half[i], max(2, int(np.ceil(2 * half[i] / spacing)) + 1))
                     for i in others]
                uu, vv = np.meshgrid(*g, indexing="ij")
                for sign in (-1.0, 1.0):
                    face = np.zeros((uu.size, 3))
                    face[:, others[0]], face[:, others[1]] = uu.ravel(), vv.ravel()
                    face[:, axis] = sign * half[axis]
                    nrm = np.zeros_like(face)
                    nrm[:, axis] = sign
                    p_list.append(face)
                    n_list.append(nrm)
            p, n = np.vstack(p_list), np.vstack(n_list)
        R = c.X_LG[:3, :3]
        pts.append(_Apply(c.X_LG, p))
        normals.append(n @ R.T)
        links += [c.link] * len(p)
    return LinkPoints(links, np.vstack(pts), np.vstack(normals))


def CollisionSpheres(collisions: list[UrdfCollision]) -> LinkPoints:
    """A sphere cover of the collision primitives (for self-penetration and fast penetration).

    A capsule becomes spheres of its radius along its axis, at most one radius apart, so the
    union equals the capsule up to a shallow scallop. A box becomes a grid of spheres whose
    radius is its smallest half extent, on its mid-plane: exact on the two large faces,
    rounded at the edges.
    """
    links, centres, radii, on_capsule = [], [], [], []
    for c in collisions:
        if c.kind == "capsule":
            r, length = c.size
            n = max(2, int(np.ceil(length / r)) + 1)
            p = np.stack([np.zeros(n), np.zeros(n), np.linspace(-length / 2, length / 2, n)], -1)
            rad = np.full(n, r)
        else:
            half = c.size / 2
            thin = int(np.argmin(half))
            r = half[thin]
            grids = []
            for i in range(3):
                if i == thin:
                    grids.append(np.zeros(1))
                else:
                    extent = max(half[i] - r, 0.0)
                    grids.append(np.linspace(-extent, extent, max(1, int(np.ceil(2 * extent / r)) + 1)))
            p = np.stack(np.meshgrid(*grids, indexing="ij"), -1).reshape(-1, 3)
            rad = np.full(len(p), r)
        centres.append(_Apply(c.X_LG, p))
        radii.append(rad)
        on_capsule.append(np.full(len(p), c.kind == "capsule"))
        links += [c.link] * len(p)
    return LinkPoints(links, np.vstack(centres), radius=np.concatenate(radii),
                      on_capsule=np.concatenate(on_capsule))


def LoadPointsFile(path: Path, collisions: list[UrdfCollision]) -> tuple[LinkPoints, LinkPoints]:
    """Reads the keypoints and contact candidates of ``hand_points.yaml``.

    Args:
        path: the YAML file.
        collisions: the hand's collision primitives; capsule contact regions lie on them.

    Returns:
        (keypoints, contact candidates with outward normals and radii: a capsule site's
        contact rolls on its capsule of that radius, a palm point's radius is 0).
    """
    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as e:
        raise ModelError(f"cannot read hand points file {path}: {e}") from e
    kp_links = [k[0] for k in data["keypoints"]]
    keypoints = LinkPoints(kp_links, np.array([k[1] for k in data["keypoints"]], float))
    capsules = {c.link: c for c in collisions if c.kind == "capsule"}
    links, pts, normals, radii = [], [], [], []
    for region in data["contact_regions"]:
        link = region["link"]
        if "points" in region:
            p = np.array(region["points"], float)
            n = np.tile(np.asarray(region["normal"], float), (len(p), 1))
        else:
            if link not in capsules:
                raise ModelError(f"{path}: contact region on '{link}' needs a capsule there")
            cap = capsules[link]
            r, length = cap.size
            R = cap.X_LG[:3, :3]
            axis = R[:, 2]
            palmar = np.asarray(region["palmar"], float)
            palmar = palmar - axis * (palmar @ axis)
            palmar /= np.linalg.norm(palmar)
            side = np.cross(axis, palmar)
            centre = cap.X_LG[:3, 3]
            p_list, n_list = [], []
            for f in region["axial"]:
                for a in np.radians(region["angles"]):
                    nrm = np.cos(a) * palmar + np.sin(a) * side
                    p_list.append(centre + axis * (f - 0.5) * length + r * nrm)
                    n_list.append(nrm)
            if region.get("tip", False):
                nrm = (axis + palmar) / np.sqrt(2)
                p_list.append(centre + axis * length / 2 + r * nrm)
                n_list.append(nrm)
            p, n = np.array(p_list), np.array(n_list)
        links += [link] * len(p)
        pts.append(p)
        normals.append(n / np.linalg.norm(n, axis=1, keepdims=True))
        radii.append(np.full(len(p), 0.0 if "points" in region else r))
    return keypoints, LinkPoints(links, np.vstack(pts), np.vstack(normals),
                                 radius=np.concatenate(radii))
