"""Liu et al.'s generalised Q1 (``Q1_ddg``): the pre-grasp quality the paper's Table II cites.

The paper computes Q1 "following Liu et al." (the Deep Differentiable Grasp planner, RSS
2020). That group's released evaluation differs from the Ferrari-Canny ``metrics.Q1`` in
four ways, whose constants live in ``GeneralizedQ1Config``:

- **Every hand contact candidate counts**, weighted by ``exp(-alpha |d|)`` with ``d`` its
  signed distance to the object: penetration counts like separation, 1 mm off weighs 0.94,
  1 cm off 0.55. There is no contact assignment and no threshold (``max_distance`` only
  drops candidates whose weight is below 0.25 %, so that a hand far away scores exactly 0).
- **Friction cones with a bounded sum of normal forces** (``sum f_N <= 1``, mu 0.7): the
  wrench set is the convex hull of the union of the candidates' cones, so its support in a
  direction is the largest support of one candidate's cone, times its weight.
- **Torques barely count:** the wrench is ``[f; s (p x f)]`` with ``p`` the contact about
  the object's centre and ``s`` 0.01 per metre (the release takes ``p`` in decimetres and
  scales the torque rows by 1e-3).
- **Directions on a grid:** the points of the 6-cube's faces with coordinates in
  ``{-1, -1/3, 1/3, 1}`` (no zero coordinate, so every direction has a force part),
  normalised: 4032 directions. Q1_ddg is the minimum over directions of the support, and for
  several objects the minimum over objects.

One candidate's support in direction ``s`` follows the release's closed form: with
``r = G^T s`` (``G`` the candidate's force-to-wrench map), ``a = r.n`` along the inward
normal and ``b = |r - a n|`` across it, the support is ``|r|^2 / a`` when ``r`` lies inside
the cone (``mu a > b``) and ``max(0, a + mu b)`` outside it; the two agree on the cone.

The metric sees almost no torque: a two-finger antipodal pinch of a sphere scores about
0.36, like three or four enclosing contacts. It is for comparison with the paper; our
``metrics.Q1`` stays the stability figure, and whether a grasp holds is simulated
(``systems/hold_test.py``).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache

import numpy as np
import torch

from mgdrake.grasp.penetration import AsArray, MeshDistanceField
from mgdrake.hand.hand_model import HandModel


@dataclass(frozen=True)
class GeneralizedQ1Config:
    """The constants of Liu et al.'s released generalised Q1 (see the module docstring)."""

    # Coulomb coefficient of every candidate's cone (the release's 0.7).
    friction: float = 0.7
    # Decay of a candidate's weight exp(-alpha |d|) with its distance [1/m]: the release's
    # alpha = 6 per decimetre.
    distance_decay: float = 60.0
    # Torque rows scale [1/m]: the release's contact points in decimetres times 1e-3.
    torque_scale: float = 0.01
    # Coordinates of the direction grid: -1 + 2 i / (levels - 1), i.e. {-1, -1/3, 1/3, 1}.
    grid_levels: int = 4
    # Candidates farther than this from an object [m] are left out (weight exp(-6) = 0.25 %):
    # a hand far away then scores exactly 0 rather than 1e-13.
    max_distance: float = 0.1

    def Validate(self) -> None:
        """Raises ``ValueError`` for constants outside their meaning."""
        if not (self.friction > 0 and self.distance_decay >= 0 and self.torque_scale >= 0
                and self.max_distance > 0):
            raise ValueError(f"GeneralizedQ1Config needs friction > 0, distance_decay >= 0, "
                             f"torque_scale >= 0 and max_distance > 0; got {self}")
        if self.grid_levels < 2:
            raise ValueError(f"grid_levels must be at least 2, got {self.grid_levels}")


@cache
def WrenchDirections(levels: int) -> np.ndarray:
    """The unit wrench directions of the release's grid.

    Args:
        levels: coordinates per axis, ``-1 + 2 i / (levels - 1)``.

    Returns:
        (D, 6) unit vectors: every grid point with a coordinate of +-1, normalised
        (4032 for 4 levels). Read-only (cached).
    """
    values = -1.0 + 2.0 * np.arange(levels) / (levels - 1)
    grid = np.array(list(itertools.product(values, repeat=6)))
    faces = grid[np.isclose(np.abs(grid).max(axis=1), 1.0)]
    directions = faces / np.linalg.norm(faces, axis=1, keepdims=True)
    directions.setflags(write=False)
    return directions


@cache
def _DirectionParts(levels: int) -> tuple[np.ndarray, ...]:
    """The grid's force parts, torque parts and their cross products, each (D, 3), and the
    squared lengths of the force and torque parts, each (D, 1)."""
    s = WrenchDirections(levels)
    s_f, s_t = s[:, :3], s[:, 3:]
    return (s_f, s_t, np.cross(s_f, s_t), (s_f ** 2).sum(axis=1, keepdims=True),
            (s_t ** 2).sum(axis=1, keepdims=True))


def ConeSupport(a: np.ndarray, b: np.ndarray, *, friction: float) -> np.ndarray:
    """One unit-normal-force cone's support, in the release's closed form.

    Args:
        a: the direction's component along the inward normal (``r.n``).
        b: the length of its component across it (``|r - (r.n) n|``).
        friction: the cone's Coulomb coefficient ``mu``.

    Returns:
        ``a + b^2 / a`` (``|r|^2 / a``: the force along ``r``) where ``r`` lies inside the
        cone (``mu a > b``), else ``max(0, a + mu b)`` (the cone's edge, or its apex); the
        two agree on the cone. Same shape as ``a``.
    """
    support = np.maximum(a + friction * b, 0.0)
    inside = friction * a > b  # implies a > 0
    support[inside] = a[inside] + b[inside] ** 2 / a[inside]
    return support


def ContactsQ1(contact_points_W, inward_normals_W, distances, com_W, *,
               config: GeneralizedQ1Config = GeneralizedQ1Config()) -> float:
    """Generalised Q1 of one object's weighted contact candidates.

    Args:
        contact_points_W: (K, 3) contact points.
        inward_normals_W: (K, 3) unit normal force directions (into the object). The value
            does not depend on the sign convention (the grid is symmetric), only on the
            normals being consistent.
        distances: (K,) the candidates' signed distances to the object [m] (their weights).
        com_W: (3,) the object's centre, the torque reference.
        config: the metric's constants.

    Returns:
        Q1_ddg >= 0; 0 for no candidate within ``config.max_distance``.
    """
    x = AsArray(contact_points_W).reshape(-1, 3)
    n = AsArray(inward_normals_W).reshape(-1, 3)
    d = AsArray(distances).reshape(-1)
    if not len(x) == len(n) == len(d):
        raise ValueError(f"need one normal and one distance per contact point; got "
                         f"{len(x)} points, {len(n)} normals, {len(d)} distances")
    near = np.abs(d) <= config.max_distance
    if not near.any():
        return 0.0
    x, n, d = x[near], n[near], d[near]
    s_f, s_t, s_ft, s_f2, s_t2 = _DirectionParts(config.grid_levels)
    # r = G^T s with G = [I; S [p]x]: r = s_f + S (s_t x p). Its parts along the normal,
    # a = r.n, and squared, |r|^2, expanded into products with the directions' fixed parts
    # (one matrix product each, not a (K, D, 3) array).
    p = x - AsArray(com_W).reshape(3)
    S = config.torque_scale
    a = s_f @ n.T + S * (s_t @ np.cross(p, n).T)
    r2 = s_f2 + 2 * S * (s_ft @ p.T) + S ** 2 * (s_t2 * (p ** 2).sum(axis=1) - (s_t @ p.T) ** 2)
    b = np.sqrt(np.maximum(r2 - a ** 2, 0.0))
    support = ConeSupport(a, b, friction=config.friction)
    weight = np.exp(-config.distance_decay * np.abs(d))
    return float((support * weight[None]).max(axis=1).min())


def GeneralizedQ1(hand: HandModel, R_WH, p_WH, q, fields: Sequence[MeshDistanceField],
                  com_W: Sequence, *, config: GeneralizedQ1Config = GeneralizedQ1Config()
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Q1_ddg of a batch of grasps of one scene, from every hand contact candidate.

    Each candidate (``hand.contact_candidates_L``, on the links' collision surfaces) is
    measured against each object's exact mesh; its contact is the surface point nearest it,
    with the object's inward normal there, weighted by its signed distance. (The release
    takes the candidate itself as the torque's point: the arms differ by ``|d|``, which at
    0.01 per metre moves the value by less than 1e-4.)

    Args:
        hand: the hand model.
        R_WH: (B, 3, 3) palm orientations.
        p_WH: (B, 3) palm positions [m].
        q: (B, 22) finger joints.
        fields: per object, its exact distance in the world.
        com_W: per object, its centre of mass (the torque reference) in the world.
        config: the metric's constants.

    Returns:
        ((B,) the minimum over objects, (B, O) per object).
    """
    config.Validate()
    if len(com_W) != len(fields):
        raise ValueError(f"need one centre per object: {len(fields)} objects, "
                         f"{len(com_W)} centres")
    with torch.no_grad():
        points_W = hand.ContactCandidates(AsArray(R_WH), AsArray(p_WH), AsArray(q))[0]
    points_W = points_W.double().cpu().numpy()
    B, C = points_W.shape[:2]
    per_object = np.zeros((B, len(fields)))
    for o, field in enumerate(fields):
        d, closest, _ = field.ClosestPoints(points_W.reshape(-1, 3))
        inward = -field.Normals(closest)
        d, closest, inward = d.reshape(B, C), closest.reshape(B, C, 3), inward.reshape(B, C, 3)
        for b in range(B):
            per_object[b, o] = ContactsQ1(closest[b], inward[b], d[b], com_W[o], config=config)
    return (per_object.min(axis=1) if len(fields) else np.zeros(B)), per_object
