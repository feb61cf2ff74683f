"""Grasp quality metrics of the paper's Table II (Q1, PN, Div) and the contact ratio.

Everything here is evaluation, not optimisation: numpy/scipy on exact geometry, no autograd.
Inputs may be numpy arrays or torch tensors; outputs are numpy arrays and floats. SI units
inside; only the reported names ``PN_mm`` and ``DiversityDeg`` carry mm and degrees.

- ``Q1``: the Ferrari-Canny epsilon metric. Each contact's Coulomb cone is linearised by
  ``num_edges`` edges (unit normal force plus ``friction`` times a unit tangent), each edge
  gives a wrench ``[f; (x - c) x f / rho]`` about the object's centre of mass ``c``, and Q1 is
  the distance from the origin to the nearest facet of their 6-D convex hull (0 when the
  origin is not strictly inside). ``rho`` is half the object's extent, the torque length of
  the force-closure energy (``mgdrake/grasp/energy.py``), so the two agree on units.
  Friction defaults to 0.5 (``Q1_FRICTION``), below the simulated 0.9 hand-object: a grasp
  that closes with 0.5 still closes when evaluation randomises friction down to 0.7
  (docs/ARCHITECTURE.md), so Q1 measures a margin rather than the best case; 0.5 is also the Dex-Net
  convention (8 edges, like ``Q1_NUM_EDGES``), so values compare with the literature.
- PN: ``GraspMetrics`` reports ``penetration.BatchPenetrationDepth`` in mm (the exact
  penetration search lives in ``mgdrake/grasp/penetration.py``).
- ``DiversityDeg``: mean over joints of the joint angle's standard deviation across grasps.
- ``ContactRatio``: the fraction of assigned contact points within ``threshold`` of their
  object's surface (the paper discards pre-grasps with an insufficient contact ratio).
- ``PaperQ1`` (``Q1_paper``): Q1 in the convention of the released evaluation code of the
  paper's lineage (UniDexGrasp and its successors): the
  contacts are every hand link's point nearest the object when it lies within 1 cm
  (``PAPER_Q1_CONTACT_THRESHOLD``), not the optimiser's assigned contacts; friction 1.0;
  torques weighted by 10 / m (torque length 0.1 m); capped at 1. It is more generous than
  ``Q1`` (more contacts, twice the friction, a torque length 2-4 times our objects' half
  extents).
- ``Q1_ddg``: Liu et al.'s own generalised Q1, the metric the paper cites, with the constants
  of that group's released code (``mgdrake/grasp/generalized_q1.py``: every hand contact
  candidate weighted by its distance, friction 0.7, torques scaled by 0.01 / m, a fixed grid
  of wrench directions). It is what compares with the paper's Table II values (Syn 0.30).
- ``GraspMetrics``: all of the above that apply to one batch of grasps of one scene.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from scipy.spatial import ConvexHull, QhullError

from mgdrake.grasp.generalized_q1 import GeneralizedQ1
from mgdrake.grasp.penetration import AsArray, BatchPenetrationDepth, MeshDistanceField
from mgdrake.hand.hand_model import HandModel

Q1_FRICTION = 0.5  # see the module docstring
Q1_NUM_EDGES = 8
# A contact point counts as touching when it is within 2 mm of the surface: the spacing of
# the signed-distance grids the optimisation uses (energy.GraspObjects), and small against
# the fingertip capsules (7 mm radius).
CONTACT_THRESHOLD = 0.002  # m
# The paper's Q1 convention (see the module docstring and PaperQ1).
PAPER_Q1_FRICTION = 1.0
PAPER_Q1_TORQUE_LENGTH = 0.1  # m: torques weighted by 10 / m
PAPER_Q1_CONTACT_THRESHOLD = 0.01  # m
# Sampling of the hand's collision primitives when looking for each link's nearest point.
LINK_AXIS_RESOLUTION = 0.5e-3  # m, along a capsule's axis
LINK_FACE_RESOLUTION = 2e-3  # m, on a box's faces
# Wrench sets whose spread is flatter than this (smallest / largest singular value) span
# fewer than 6 dimensions: their hull has no interior, whatever rounding makes of it.
_RANK_TOLERANCE = 1e-9


# --------------------------------------------------------------------------------------- Q1
def FrictionConeEdges(inward_normals: np.ndarray, *, friction: float = Q1_FRICTION,
                      num_edges: int = Q1_NUM_EDGES) -> np.ndarray:
    """Edges of the linearised friction cones.

    The cone's roll about each normal follows from a fixed world helper axis, so it is
    deterministic; Q1 is therefore rotation invariant only up to the linearisation (the
    polygon is inscribed in the cone, at worst ``cos(pi / num_edges)`` of its radius).

    Args:
        inward_normals: (K, 3) unit normal force directions (into the object).
        friction: Coulomb coefficient ``mu``.
        num_edges: edges per cone.

    Returns:
        (K, num_edges, 3) forces ``n + mu (cos(a) t1 + sin(a) t2)``: unit normal component.
    """
    n = np.asarray(inward_normals, dtype=np.float64)
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    angle = 2 * np.pi * np.arange(num_edges) / num_edges
    tangent = (np.cos(angle)[None, :, None] * t1[:, None] +
               np.sin(angle)[None, :, None] * t2[:, None])
    return n[:, None] + friction * tangent


def ContactWrenches(contact_points_W, outward_normals_W, com_W, *, torque_length: float,
                    friction: float = Q1_FRICTION,
                    num_edges: int = Q1_NUM_EDGES) -> np.ndarray:
    """The primitive wrenches of the linearised friction cones.

    Args:
        contact_points_W: (K, 3) contact points on the object.
        outward_normals_W: (K, 3) the object's outward surface normals there (need not be
            unit length).
        com_W: (3,) the object's centre of mass.
        torque_length: ``rho`` [m]; torques are divided by it to weigh like forces.
        friction: Coulomb coefficient.
        num_edges: edges per cone.

    Returns:
        (K * num_edges, 6) wrenches ``[f; (x - c) x f / rho]``.
    """
    x = AsArray(contact_points_W).reshape(-1, 3)
    n = AsArray(outward_normals_W).reshape(-1, 3)
    c = AsArray(com_W).reshape(3)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    if len(n) != len(x) or np.any(norm < 1e-12):
        raise ValueError(f"need one non-zero normal per contact point; got {len(x)} points, "
                         f"{len(n)} normals, {int(np.sum(norm < 1e-12))} of them zero")
    if not torque_length > 0:
        raise ValueError(f"torque_length must be positive (half the object's extent), "
                         f"got {torque_length}")
    f = FrictionConeEdges(-n / norm, friction=friction, num_edges=num_edges)
    torque = np.cross(np.broadcast_to((x - c)[:, None], f.shape), f) / torque_length
    return np.concatenate([f, torque], axis=-1).reshape(-1, 6)


def WrenchHullEpsilon(wrenches: np.ndarray) -> float:
    """Distance from the origin to the nearest facet of the wrenches' convex hull.

    Args:
        wrenches: (M, D) points.

    Returns:
        The distance when the origin is strictly inside a full-dimensional hull, else 0.
    """
    w = np.asarray(wrenches, dtype=np.float64)
    M, D = w.shape
    if M <= D:
        return 0.0
    # Rounding can make a flat set (e.g. two antipodal contacts, whose torque about their
    # common line is exactly zero) look full-dimensional with a zero-width interior.
    spread = np.linalg.svd(w - w.mean(axis=0), compute_uv=False)
    if spread[-1] <= _RANK_TOLERANCE * spread[0]:
        return 0.0
    try:
        hull = ConvexHull(w, qhull_options="Qx")
    except (QhullError, ValueError):
        return 0.0
    # Facets satisfy a.x + b <= 0 inside with unit a: -b is the origin's distance to each.
    epsilon = float(np.min(-hull.equations[:, -1]))
    return epsilon if epsilon > 1e-12 else 0.0


def Q1(contact_points_W, outward_normals_W, com_W, *, torque_length: float,
       friction: float = Q1_FRICTION, num_edges: int = Q1_NUM_EDGES) -> float:
    """Ferrari-Canny epsilon quality of one object's contacts.

    The hull of the union of the cone-edge wrenches is the L1 grasp wrench space (total
    normal force at most 1); Q1 is the largest wrench it resists in every direction.

    Args:
        contact_points_W: (K, 3) contact points on the object.
        outward_normals_W: (K, 3) outward surface normals at them.
        com_W: (3,) the object's centre of mass (the torque reference).
        torque_length: ``rho`` [m], half the object's extent by convention.
        friction: Coulomb coefficient of the linearised cones (default 0.5, see the module
            docstring).
        num_edges: edges per cone.

    Returns:
        Q1 >= 0 (dimensionless: forces in units of the normal force, torques over ``rho``);
        0 without force closure, including fewer than 2 contacts.
    """
    if len(AsArray(contact_points_W).reshape(-1, 3)) == 0:
        return 0.0
    return WrenchHullEpsilon(ContactWrenches(
        contact_points_W, outward_normals_W, com_W, torque_length=torque_length,
        friction=friction, num_edges=num_edges))


def GraspQ1(contact_points_W: Sequence, outward_normals_W: Sequence, com_W: Sequence, *,
            torque_length: float | Sequence[float],
            friction: float | Sequence[float] = Q1_FRICTION,
            num_edges: int = Q1_NUM_EDGES) -> tuple[np.ndarray, float]:
    """Q1 of every object of one multi-object grasp.

    Args:
        contact_points_W: per object, (K_o, 3) contact points.
        outward_normals_W: per object, (K_o, 3) outward normals.
        com_W: per object, (3,) centre of mass.
        torque_length: per object (or one for all) torque length [m].
        friction: per object (or one for all) friction coefficient.
        num_edges: edges per cone.

    Returns:
        (per-object Q1 (O,), their minimum): the grasp is as good as its worst-held object,
        and the minimum is what is reported (0 for no objects).
    """
    O = len(contact_points_W)
    rho = np.broadcast_to(np.asarray(torque_length, dtype=np.float64), (O,))
    mu = np.broadcast_to(np.asarray(friction, dtype=np.float64), (O,))
    per_object = np.array([
        Q1(contact_points_W[o], outward_normals_W[o], com_W[o], torque_length=float(rho[o]),
           friction=float(mu[o]), num_edges=num_edges) for o in range(O)])
    return per_object, float(per_object.min()) if O else 0.0


# ----------------------------------------------------------------------- diversity, contact
def DiversityDeg(q) -> float:
    """The paper's Div: mean over joints of the joint angle's standard deviation, degrees.

    Args:
        q: (N, J) joint angles [rad] of N grasps (J = 22, or the 18 actuated joints to
            leave out the coupled distal joints).

    Returns:
        ``mean_j std_n(q[n, j])`` in degrees (population std; 0 for fewer than 2 grasps).
    """
    q = AsArray(q)
    if q.ndim != 2:
        raise ValueError(f"q must be (N, J) joint angles, got shape {q.shape}")
    if len(q) < 2:
        return 0.0
    # Relative to the first grasp, identical grasps give exactly 0 (std is shift invariant).
    return float(np.degrees((q - q[0]).std(axis=0)).mean())


def _PerGrasp(contact_distances) -> list[np.ndarray]:
    """Per-grasp arrays of distances from a (N, ...) array or a list of ragged arrays."""
    if isinstance(contact_distances, (np.ndarray, torch.Tensor)):
        d = AsArray(contact_distances)
        return list(d.reshape(len(d), -1)) if d.ndim > 1 else [d]
    return [np.concatenate([AsArray(a).reshape(-1) for a in g]) if isinstance(g, (list, tuple))
            else AsArray(g).reshape(-1) for g in contact_distances]


def ContactRatio(contact_distances, *, threshold: float = CONTACT_THRESHOLD,
                 per_object: bool = False) -> np.ndarray:
    """Fraction of assigned contact points that touch their object.

    A contact point touches when its signed distance to its object's surface is within
    ``threshold`` either way (``|d| <= threshold``): a point deeper inside is penetration
    (reported by PN), not contact. NaN entries are padding and are ignored.

    Args:
        contact_distances: (N, O, K) signed distances [m] of each grasp's K contact points
            on each of O objects (any (N, ...) shape; a 1-D array is one grasp), or a list
            of N per-grasp arrays (or per-grasp lists of per-object arrays) when the counts
            differ.
        threshold: the contact tolerance [m] (default 2 mm, the optimisation's SDF grid
            spacing).
        per_object: with an (N, O, K) array, return (N, O) ratios per object.

    Returns:
        (N,) ratios in [0, 1] ((N, O) with ``per_object``); 0 for a grasp with no points.
    """
    if per_object:
        d = AsArray(contact_distances)
        if d.ndim != 3:
            raise ValueError(f"per_object needs (N, O, K) distances, got shape {d.shape}")
        valid = ~np.isnan(d)
        touching = (np.abs(np.nan_to_num(d, nan=np.inf)) <= threshold).sum(axis=2)
        return np.where(valid.any(axis=2), touching / np.maximum(valid.sum(axis=2), 1), 0.0)
    ratios = []
    for d in _PerGrasp(contact_distances):
        d = d[~np.isnan(d)]
        ratios.append(float(np.mean(np.abs(d) <= threshold)) if len(d) else 0.0)
    return np.array(ratios)


def ObjectsInContact(contact_distances, *, threshold: float = CONTACT_THRESHOLD,
                     min_contacts: int = 1) -> np.ndarray:
    """Fraction of objects that at least ``min_contacts`` contact points touch.

    Args:
        contact_distances: (N, O, K) signed distances [m] (NaN for padding).
        threshold: the contact tolerance [m], as in ``ContactRatio``.
        min_contacts: touching points an object needs to count.

    Returns:
        (N,) fractions in [0, 1].
    """
    d = AsArray(contact_distances)
    if d.ndim != 3:
        raise ValueError(f"need (N, O, K) distances, got shape {d.shape}")
    touching = (np.abs(np.nan_to_num(d, nan=np.inf)) <= threshold).sum(axis=2)
    return (touching >= min_contacts).mean(axis=1) if d.shape[1] else np.zeros(len(d))


# --------------------------------------------------------------------------------- together
def _Matrix4(X) -> np.ndarray:
    """A 4x4 homogeneous matrix from a Drake RigidTransform or an array."""
    if hasattr(X, "GetAsMatrix4"):
        return np.asarray(X.GetAsMatrix4(), dtype=np.float64)
    return AsArray(X).reshape(4, 4)


def _PerObject(x, O: int) -> list[np.ndarray]:
    """Per-object (B, K_o, 3) arrays from a (B, O, K, 3) array or a list over objects."""
    if isinstance(x, (np.ndarray, torch.Tensor)):
        x = AsArray(x)
        if x.ndim != 4 or x.shape[1] != O:
            raise ValueError(f"expected (B, {O}, K, 3) contact arrays, got shape {x.shape}")
        return [x[:, o] for o in range(O)]
    if len(x) != O:
        raise ValueError(f"expected contact arrays for {O} objects, got {len(x)}")
    return [AsArray(a) for a in x]


def _PrimitiveSamples(kind: str, size: np.ndarray) -> tuple[np.ndarray, float]:
    """Points (N, 3) in a primitive's frame whose distance minus the returned radius is the
    primitive's distance: a capsule's axis, or a box's faces."""
    if kind == "capsule":
        radius, length = float(size[0]), float(size[1])
        z = np.linspace(-length / 2, length / 2, int(np.ceil(length / LINK_AXIS_RESOLUTION)) + 1)
        return np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=1), radius
    half = np.asarray(size, dtype=np.float64) / 2
    faces = []
    for axis in range(3):
        a, b = [i for i in range(3) if i != axis]
        u, v = (np.linspace(-half[i], half[i], int(np.ceil(2 * half[i] / LINK_FACE_RESOLUTION))
                            + 1) for i in (a, b))
        U, V = np.meshgrid(u, v, indexing="ij")
        for sign in (-1.0, 1.0):
            face = np.zeros((U.size, 3))
            face[:, a], face[:, b], face[:, axis] = U.ravel(), V.ravel(), sign * half[axis]
            faces.append(face)
    return np.concatenate(faces), 0.0


def LinkContacts(hand: HandModel, R_WH, p_WH, q, field: MeshDistanceField, *,
                 threshold: float = PAPER_Q1_CONTACT_THRESHOLD
                 ) -> list[tuple[np.ndarray, np.ndarray, list[str]]]:
    """Each hand link's point nearest an object, where the link is within ``threshold``.

    The link's collision primitives are sampled (capsule axes every 0.5 mm, box faces every
    2 mm); the link's distance is its nearest sample's signed distance minus the capsule
    radius, and its contact is the object surface point nearest that sample, with the
    object's outward normal there.

    Args:
        hand: the hand model.
        R_WH: (B, 3, 3) palm orientations.
        p_WH: (B, 3) palm positions [m].
        q: (B, 22) finger joints.
        field: the object's exact distance, in the world.
        threshold: links farther than this [m] have no contact.

    Returns:
        Per grasp: (K, 3) contact points on the object, (K, 3) outward normals, and the K
        link names.
    """
    collisions = hand.urdf.collisions
    samples = [_PrimitiveSamples(c.kind, c.size) for c in collisions]
    with torch.no_grad():
        R_WL, p_WL = hand.LinkPoses(AsArray(R_WH), AsArray(p_WH), AsArray(q))
    R_WL, p_WL = R_WL.double().cpu().numpy(), p_WL.double().cpu().numpy()
    B = len(p_WL)
    points_W, owner = [], []
    for i, (c, (points_G, _)) in enumerate(zip(collisions, samples)):
        link = hand.link_names.index(c.link)
        points_L = points_G @ c.X_LG[:3, :3].T + c.X_LG[:3, 3]
        points_W.append(np.einsum("bij,nj->bni", R_WL[:, link], points_L) + p_WL[:, None, link])
        owner.append(np.full(len(points_G), i))
    points_W, owner = np.concatenate(points_W, axis=1), np.concatenate(owner)
    radius = np.array([r for _, r in samples])[owner]
    d, closest, _ = field.ClosestPoints(points_W.reshape(-1, 3))
    d = d.reshape(B, -1) - radius
    closest = closest.reshape(B, -1, 3)
    link_of = np.array([c.link for c in collisions])[owner]
    links = list(dict.fromkeys(c.link for c in collisions))
    # (B, links): each link's nearest sample, for all grasps at once.
    rows = [np.flatnonzero(link_of == link) for link in links]
    nearest = np.stack([r[np.argmin(d[:, r], axis=1)] for r in rows], axis=1)
    touching = np.take_along_axis(d, nearest, axis=1) <= threshold
    out = []
    for b in range(B):
        x = closest[b, nearest[b, touching[b]]].reshape(-1, 3)
        out.append((x, field.Normals(x) if len(x) else np.zeros((0, 3)),
                    [link for link, t in zip(links, touching[b]) if t]))
    return out


def PaperQ1(hand: HandModel, R_WH, p_WH, q, fields: Sequence[MeshDistanceField],
            com_W: Sequence) -> tuple[np.ndarray, np.ndarray]:
    """Q1 in the paper's convention (see the module docstring), per grasp and object.

    Args:
        hand: the hand model.
        R_WH: (B, 3, 3) palm orientations.
        p_WH: (B, 3) palm positions [m].
        q: (B, 22) finger joints.
        fields: per object, its exact distance in the world.
        com_W: per object, the torque reference (its centre of mass) in the world.

    Returns:
        ((B,) the minimum over objects, (B, O) per object), each at most 1.
    """
    B, O = len(AsArray(p_WH)), len(fields)
    per_object = np.zeros((B, O))
    for o, field in enumerate(fields):
        for b, (x, n, _) in enumerate(LinkContacts(hand, R_WH, p_WH, q, field)):
            per_object[b, o] = min(1.0, Q1(x, n, AsArray(com_W[o]),
                                           torque_length=PAPER_Q1_TORQUE_LENGTH,
                                           friction=PAPER_Q1_FRICTION))
    return (per_object.min(axis=1) if O else np.zeros(B)), per_object


def GraspMetrics(hand: HandModel, R_WH, p_WH, q, contact_points_W, specs: Sequence,
                 X_WO: Sequence, *, contact_normals_W=None,
                 friction: float | None = Q1_FRICTION, num_edges: int = Q1_NUM_EDGES,
                 table_z: float = 0.0,
                 contact_threshold: float = CONTACT_THRESHOLD,
                 paper_q1: bool = True, ddg_q1: bool = True) -> dict[str, np.ndarray]:
    """Q1, PN, contact ratio and Liu et al.'s Q1 of a batch of grasps of one scene.

    For each object, the assigned contact points are measured against its exact mesh: those
    within ``contact_threshold`` count as touching (``contact_ratio``), and only they enter
    that object's Q1, projected onto the surface, with the distance gradient there as the
    normal (``MeshDistanceField.Normals``); a point that does not touch applies no force.
    Q1 is about the object frame's origin (its centre of mass) with torque length half the
    object's extent, as in the force-closure energy.

    Args:
        hand: the hand model.
        R_WH: (B, 3, 3) palm orientations.
        p_WH: (B, 3) palm positions [m].
        q: (B, 22) finger joints (already coupled).
        contact_points_W: (B, O, K, 3) contact points, or a list over objects of (B, K_o, 3).
        specs: the O ``ObjectSpec``s (``LoadMesh()``: mesh in the object frame).
        X_WO: their O poses (Drake ``RigidTransform``s or 4x4 arrays).
        contact_normals_W: optional outward normals, shaped like ``contact_points_W``, to
            use instead of the mesh's.
        friction: Q1 friction coefficient; None uses each spec's own ``friction``.
        num_edges: edges per friction cone.
        table_z: height of the table top [m].
        contact_threshold: contact tolerance [m].
        paper_q1: also compute Q1 in the lineage's convention (about 30 ms per grasp and
            object, most of it the 6-D hull).
        ddg_q1: also compute Liu et al.'s generalised Q1 (``GeneralizedQ1``, 25-50 ms per
            grasp and object on a loaded machine).

    Returns:
        {"Q1": (B,) minimum over objects, "Q1_per_object": (B, O), "PN_mm": (B,),
        "contact_ratio": (B,) over all assigned points}, and with ``paper_q1`` "Q1_paper"
        (B,) and "Q1_paper_per_object" (B, O) in the lineage's convention (``PaperQ1``),
        with ``ddg_q1`` "Q1_ddg" (B,) and "Q1_ddg_per_object" (B, O) (``GeneralizedQ1``).
    """
    O = len(specs)
    if len(X_WO) != O:
        raise ValueError(f"need one pose per object: {O} specs, {len(X_WO)} poses")
    X = [_Matrix4(x) for x in X_WO]
    fields = [MeshDistanceField(s.LoadMesh().apply_transform(x)) for s, x in zip(specs, X)]
    per_object_points = _PerObject(contact_points_W, O)
    normals = None if contact_normals_W is None else _PerObject(contact_normals_W, O)
    B = len(AsArray(q))
    q1 = np.zeros((B, O))
    distances = []
    for o in range(O):
        x = per_object_points[o].reshape(B, -1, 3)
        K = x.shape[1]
        d, closest, _ = fields[o].ClosestPoints(x.reshape(-1, 3))
        n = (normals[o].reshape(B, K, 3) if normals is not None
             else fields[o].Normals(closest).reshape(B, K, 3))
        d, closest = d.reshape(B, K), closest.reshape(B, K, 3)
        distances.append(d)
        mu = specs[o].friction if friction is None else friction
        for b in range(B):
            touching = np.abs(d[b]) <= contact_threshold
            q1[b, o] = Q1(closest[b][touching], n[b][touching], X[o][:3, 3],
                          torque_length=specs[o].extent / 2, friction=mu, num_edges=num_edges)
    pn = BatchPenetrationDepth(hand, R_WH, p_WH, q, fields, table_z=table_z)["max"]
    ratio = ContactRatio([[d[b] for d in distances] for b in range(B)],
                         threshold=contact_threshold)
    out = {"Q1": q1.min(axis=1) if O else np.zeros(B), "Q1_per_object": q1,
           "PN_mm": 1000.0 * pn, "contact_ratio": ratio}
    if paper_q1:
        out["Q1_paper"], out["Q1_paper_per_object"] = PaperQ1(hand, R_WH, p_WH, q, fields,
                                                              [x[:3, 3] for x in X])
    if ddg_q1:
        out["Q1_ddg"], out["Q1_ddg_per_object"] = GeneralizedQ1(hand, R_WH, p_WH, q, fields,
                                                                [x[:3, 3] for x in X])
    return out
