"""Exact penetration depth of the hand's collision geometry into object meshes and the table.

The paper's PN (Table II), measured independently of any point set the optimisation used:
the hand's collision capsules and boxes come from the URDF, the objects' distance from
open3d's exact mesh signed distance (``MeshDistanceField``), and the deepest intrusion is
found by branch and bound (``BatchPenetrationDepth`` gives the definition and its
tolerance). ``MeshDistanceField`` also serves the metrics' contact queries
(``metrics.LinkContacts``) and the diffusion sampler's contact assignment.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import open3d as o3d
import torch
import trimesh
from scipy.optimize import minimize_scalar

from mgdrake.hand.hand_model import HandModel

# Penetration search resolutions (see BatchPenetrationDepth for the resulting tolerance).
CAPSULE_RESOLUTION = 0.25e-3  # m, along a capsule's axis
BOX_RESOLUTION = 0.5e-3  # m, edge of the finest squares on a box's faces
BOX_INTERIOR_RESOLUTION = 2e-3  # m, edge of the finest cubes inside a box
_MAX_POLISHED = 3  # per grasp and object: the best leaves polished by local optimisation
_POLISH_ITERATIONS = 40
_POLISH_STEP = 1e-7  # m: the box polish stops below this step
_CHUNK = 128  # grasps per branch-and-bound pass, which bounds its memory
NORMAL_STEP = 0.5e-3  # m, central-difference step of MeshDistanceField.Normals


def AsArray(x) -> np.ndarray:
    """A float64 numpy copy of an array-like or torch tensor."""
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    return np.array(x, dtype=np.float64)


class MeshDistanceField:
    """Exact signed distance to one watertight mesh (open3d), built once, queried often.

    Queries run in float32 (open3d), so points are taken relative to the mesh's bounding
    box centre: the rounding is then ~1e-8 m for hand-sized scenes anywhere in the world.

    Args:
        mesh: a watertight mesh (in the frame the query points are given in).
    """

    def __init__(self, mesh: trimesh.Trimesh):
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        self.lower, self.upper = vertices.min(axis=0), vertices.max(axis=0)
        self._origin = (self.lower + self.upper) / 2
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(
            o3d.core.Tensor((vertices - self._origin).astype(np.float32)),
            o3d.core.Tensor(np.asarray(mesh.faces, dtype=np.uint32)))

    def _Query(self, points: np.ndarray) -> o3d.core.Tensor:
        local = np.asarray(points, dtype=np.float64).reshape(-1, 3) - self._origin
        return o3d.core.Tensor(np.ascontiguousarray(local, dtype=np.float32))

    def SignedDistance(self, points: np.ndarray) -> np.ndarray:
        """(N,) signed distances of points (N, 3); negative inside."""
        if len(points) == 0:
            return np.zeros(0)
        return self._scene.compute_signed_distance(self._Query(points)).numpy().astype(
            np.float64)

    def ClosestPoints(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Signed distances (N,), closest surface points (N, 3) and their face normals (N, 3)."""
        if len(points) == 0:
            return np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))
        query = self._Query(points)
        closest = self._scene.compute_closest_points(query)
        d = self._scene.compute_signed_distance(query).numpy().astype(np.float64)
        p = closest["points"].numpy().astype(np.float64) + self._origin
        return d, p, closest["primitive_normals"].numpy().astype(np.float64)

    def Normals(self, points: np.ndarray, *, step: float = NORMAL_STEP) -> np.ndarray:
        """(N, 3) unit outward normals: the distance gradient by central differences.

        Unlike face normals, this is smooth over a faceted curved surface (exact on flat
        faces more than ``step`` from an edge), and it is how the optimisation's SDF grids
        define normals.
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        offsets = step * np.concatenate([np.eye(3), -np.eye(3)])
        d = self.SignedDistance((points[:, None] + offsets[None]).reshape(-1, 3))
        d = d.reshape(-1, 6)
        gradient = d[:, :3] - d[:, 3:]
        return gradient / np.maximum(np.linalg.norm(gradient, axis=1, keepdims=True), 1e-12)

    def DistanceToBounds(self, points: np.ndarray) -> np.ndarray:
        """(N,) distance to the mesh's bounding box (0 inside it): a lower bound on |sd|
        outside the box."""
        gap = np.maximum(self.lower - points, 0) + np.maximum(points - self.upper, 0)
        return np.linalg.norm(gap, axis=-1)


@dataclass
class _Primitives:
    """The hand's collision capsules and boxes as arrays, in ``urdf.collisions`` order.

    The search over a primitive starts from its seed cells, padded to S per primitive:
    (centre, half-size, leaf half-size) in the geometry frame. A zero half-size is a point
    or, on one axis, a face.
    """

    names: list[str]
    is_capsule: np.ndarray  # (P,) bool; the others are boxes
    link_index: np.ndarray  # (P,) into hand.link_names
    X_LG: np.ndarray  # (P, 4, 4)
    radius: np.ndarray  # (P,) capsule radius; 0 for a box
    half_extent: np.ndarray  # (P, 3) in the geometry frame: capsule (0, 0, L/2), box size/2
    seed_u: np.ndarray  # (P, S, 3) seed cell centres
    seed_h: np.ndarray  # (P, S, 3) seed cell half-sizes
    seed_leaf: np.ndarray  # (P, S, 3) half-sizes below which the seed's cells stop splitting
    seed_valid: np.ndarray  # (P, S) bool
    leaf_reach: np.ndarray  # (P,) the largest leaf half-diagonal: the search's tolerance


def _Seeds(kind: str, half: np.ndarray, capsule_resolution: float, box_resolution: float,
           interior_resolution: float) -> list[tuple]:
    """Seed cells (u, h, leaf half-size) of one primitive."""
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    if kind == "capsule":
        # The axis segment, and its two ends exactly.
        leaf = np.array([0.0, 0.0, capsule_resolution / 2])
        return [(np.zeros(3), half, leaf)] + [(e * half, np.zeros(3), leaf) for e in
                                              (np.array([0, 0, -1.0]), np.array([0, 0, 1.0]))]
    # A box: its six faces searched finely (2-D cells whose centres lie on the surface, so
    # a shallow flat contact is seen at once), its solid interior coarsely (it can only be
    # deeper than the surface when an object's core lies inside the box, a gross
    # penetration), and its vertices exactly.
    seeds = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            u = np.zeros(3)
            u[axis] = sign * half[axis]
            h = half.copy()
            h[axis] = 0.0
            leaf = np.full(3, box_resolution / 2)
            leaf[axis] = 0.0
            seeds.append((u, h, leaf))
    seeds.append((np.zeros(3), half, np.full(3, interior_resolution / 2)))
    seeds += [(c * half, np.zeros(3), np.zeros(3)) for c in corners]
    return seeds


def _HandPrimitives(hand: HandModel, capsule_resolution: float, box_resolution: float,
                    interior_resolution: float = BOX_INTERIOR_RESOLUTION) -> _Primitives:
    collisions = hand.urdf.collisions
    radius, half, seeds = [], [], []
    for c in collisions:
        if c.kind == "capsule":
            radius.append(float(c.size[0]))
            half.append(np.array([0.0, 0.0, c.size[1] / 2]))
        else:
            radius.append(0.0)
            half.append(np.asarray(c.size, dtype=np.float64) / 2)
        seeds.append(_Seeds(c.kind, half[-1], capsule_resolution, box_resolution,
                            interior_resolution))
    P, S = len(collisions), max(len(x) for x in seeds)
    seed = np.zeros((3, P, S, 3))
    valid = np.zeros((P, S), dtype=bool)
    for i, cells in enumerate(seeds):
        for j, cell in enumerate(cells):
            seed[:, i, j] = cell
            valid[i, j] = True
    leaf_reach = np.linalg.norm(seed[2], axis=2).max(axis=1)
    return _Primitives([c.name for c in collisions],
                       np.array([c.kind == "capsule" for c in collisions]),
                       np.array([hand.link_names.index(c.link) for c in collisions]),
                       np.stack([c.X_LG for c in collisions]), np.array(radius),
                       np.stack(half), seed[0], seed[1], seed[2], valid, leaf_reach)


def _PrimitivePoses(hand: HandModel, prims: _Primitives, R_WH, p_WH, q):
    """World poses (B, P, 3, 3), (B, P, 3) of the collision primitives."""
    with torch.no_grad():
        R_WL, p_WL = hand.LinkPoses(R_WH, p_WH, q)
    R_WL = R_WL.detach().cpu().numpy().astype(np.float64)[:, prims.link_index]
    p_WL = p_WL.detach().cpu().numpy().astype(np.float64)[:, prims.link_index]
    R_WG = R_WL @ prims.X_LG[None, :, :3, :3]
    p_WG = p_WL + np.einsum("bpij,pj->bpi", R_WL, prims.X_LG[:, :3, 3])
    return R_WG, p_WG


def _Split(inst, obj, u, h, leaf):
    """Halves every cell along each axis longer than its leaf size."""
    for k in range(3):
        m = h[:, k] > leaf[:, k] * (1 + 1e-9)
        if not m.any():
            continue
        hk = h[m].copy()
        hk[:, k] /= 2
        lo, hi = u[m].copy(), u[m].copy()
        lo[:, k] -= hk[:, k]
        hi[:, k] += hk[:, k]
        inst = np.concatenate([inst[~m], inst[m], inst[m]])
        obj = np.concatenate([obj[~m], obj[m], obj[m]])
        u = np.concatenate([u[~m], lo, hi])
        h = np.concatenate([h[~m], hk, hk])
        leaf = np.concatenate([leaf[~m], leaf[m], leaf[m]])
    return inst, obj, u, h, leaf


def _ObjectDepths(prims: _Primitives, R_WG: np.ndarray, p_WG: np.ndarray,
                  fields: list[MeshDistanceField]) -> np.ndarray:
    """(B, O) maximum penetration depths by branch and bound, then local polishing."""
    B, P = p_WG.shape[:2]
    O = len(fields)
    R = R_WG.reshape(B * P, 3, 3)
    p = p_WG.reshape(B * P, 3)
    prim_of = np.tile(np.arange(P), B)
    # Per primitive instance and object: the best depth found and where (geometry frame).
    found = np.full(B * P * O, -np.inf)
    found_u = np.zeros((B * P * O, 3))

    # Every seed cell of every primitive instance, against every object.
    inst, s = np.nonzero(prims.seed_valid[prim_of])
    inst, s = np.repeat(inst, O), np.repeat(s, O)
    obj = np.tile(np.arange(O), len(inst) // O)
    u, h = prims.seed_u[prim_of[inst], s], prims.seed_h[prim_of[inst], s]
    leaf = prims.seed_leaf[prim_of[inst], s]
    best = np.zeros((B, O))  # depths are clipped at 0: cells that cannot beat 0 are dropped
    while len(inst):
        prim = prim_of[inst]
        x = p[inst] + np.einsum("nij,nj->ni", R[inst], u)
        reach = np.linalg.norm(h, axis=1)
        f = np.full(len(inst), -np.inf)
        for o, field in enumerate(fields):
            sel = np.flatnonzero(obj == o)
            # Outside the mesh's bounding box the distance is at least the distance to the
            # box: skip the exact query for cells that cannot beat the best so far.
            gap = field.DistanceToBounds(x[sel])
            bound = np.where(gap > 0, prims.radius[prim[sel]] - gap + reach[sel], np.inf)
            sel = sel[bound > best[inst[sel] // P, o]]
            f[sel] = prims.radius[prim[sel]] - field.SignedDistance(x[sel])
        # The best value and a point attaining it, per (instance, object).
        key = inst * O + obj
        np.maximum.at(found, key, f)
        hit = np.isfinite(f) & (f == found[key])
        found_u[key[hit]] = u[hit]
        best = np.maximum(best, found.reshape(B, P, O).max(axis=1))
        # The depth is 1-Lipschitz in position: a cell holds at most f + reach.
        is_leaf = np.all(h <= leaf * (1 + 1e-9), axis=1)
        keep = (f + reach > best[inst // P, obj]) & ~is_leaf
        inst, obj, u, h, leaf = _Split(inst[keep], obj[keep], u[keep], h[keep], leaf[keep])

    # Polish the few leaves that could hold the maximum with a bounded local search.
    found = found.reshape(B * P, O)
    found_u = found_u.reshape(B * P, O, 3)
    for b in range(B):
        for o in range(O):
            rows = np.arange(b * P, (b + 1) * P)
            # A leaf whose centre is just outside may still cover a penetrating point.
            candidates = rows[found[rows, o] + prims.leaf_reach > best[b, o]]
            candidates = candidates[np.argsort(-found[candidates, o], kind="stable")]
            for i in candidates[:_MAX_POLISHED]:
                depth = _Polish(fields[o], prims, prim_of[i], R[i], p[i], found_u[i, o])
                best[b, o] = max(best[b, o], depth)
    return best


def _Polish(field: MeshDistanceField, prims: _Primitives, prim: int, R: np.ndarray,
            p: np.ndarray, u: np.ndarray) -> float:
    """Local maximum of the depth near ``u`` within one primitive."""
    half = prims.half_extent[prim]
    if prims.is_capsule[prim]:
        # Capsule: 1-D bounded search along the axis, one leaf either side. The depth
        # r - sd(axis point) is exact for the capsule as the axis swept by a ball.
        r, axis, t0 = prims.radius[prim], R[:, 2], u[2]
        step = 2 * prims.seed_leaf[prim, 0, 2]
        lo, hi = max(-half[2], t0 - step), min(half[2], t0 + step)
        if hi <= lo:
            return -np.inf
        result = minimize_scalar(lambda t: field.SignedDistance((p + t * axis)[None])[0],
                                 bounds=(lo, hi), method="bounded",
                                 options={"xatol": 1e-7})
        return float(r - result.fun)

    # Box: projected gradient ascent of -sd over the solid box, with the exact distance
    # gradient (the unit vector from the closest surface point; the face normal on the
    # surface). |grad| = 1, so a step moves the depth by about its length: start at a leaf
    # size, grow on success, halve on failure.
    def Evaluate(v):
        x = p + R @ v
        d, closest, normal = field.ClosestPoints(x[None])
        offset = x - closest[0]
        length = np.linalg.norm(offset)
        gradient = offset / length * np.sign(d[0]) if length > 1e-9 else normal[0]
        return d[0], R.T @ gradient

    v = np.clip(u, -half, half)
    d, gradient = Evaluate(v)
    step = float(prims.leaf_reach[prim])
    for _ in range(_POLISH_ITERATIONS):
        trial = np.clip(v - step * gradient, -half, half)
        if np.linalg.norm(trial - v) < _POLISH_STEP:
            break  # at a vertex, edge or face the gradient leaves the box through
        d_trial, gradient_trial = Evaluate(trial)
        if d_trial < d:
            v, d, gradient = trial, d_trial, gradient_trial
            step *= 1.5
        else:
            step /= 2
            if step < _POLISH_STEP:
                break
    return float(-d)


def BatchPenetrationDepth(hand: HandModel, R_WH, p_WH, q,
                          meshes_W: Sequence[trimesh.Trimesh | MeshDistanceField], *,
                          table_z: float = 0.0, capsule_resolution: float = CAPSULE_RESOLUTION,
                          box_resolution: float = BOX_RESOLUTION) -> dict:
    """Maximum penetration of the hand's collision geometry into objects and the table.

    Depth of a capsule into a mesh: ``max over its axis of (r - sd(axis point))``, the
    intrusion of the capsule as the axis segment swept by a ball of radius ``r``. Depth of a
    box: ``max over the solid box of -sd`` (faces and interior: a box around an object's
    core is as deep as its deepest interior point). Both are clipped at 0.

    Both maxima are found by branch and bound on the 1-Lipschitz depth. Cells (axis
    segments; squares on the box faces; cubes inside the box; plus the exact end points and
    vertices) are split until ``capsule_resolution`` (segment length), ``box_resolution``
    (square edge) or ``BOX_INTERIOR_RESOLUTION`` (cube edge); a cell is dropped as soon as
    its centre's depth plus its half-diagonal cannot beat the best depth found. The best
    few leaves are then polished by a local search (Brent along a capsule axis, projected
    gradient ascent in a box). Every reported depth is the depth at an actual point of the
    geometry, so it never overestimates. It underestimates by at most the leaf
    half-diagonal in the worst case, a kink of the distance at the maximum: 0.125 mm for
    capsules and 0.35 mm for box faces at the defaults, and 1.7 mm for box interiors, which
    only matter in gross penetrations. Where the distance is smooth at the maximum or the
    maximum is at a vertex or on a face (flat contact), the polish leaves only float32
    rounding (~1e-8 m). The result does not depend on any point set used in optimisation.

    Cost: a few ms per grasp for curved objects; flat face-on-face contact refines the whole
    touching area to ``box_resolution`` (~30 ms for a 35 x 80 mm palm contact).

    Table depth is analytic: ``table_z - lowest point``, the lowest point of a capsule being
    its lower axis end minus ``r`` and of a box its lowest vertex.

    Args:
        hand: the hand model (collision geometry from its URDF).
        R_WH: (B, 3, 3) palm orientations.
        p_WH: (B, 3) palm positions [m].
        q: (B, 22) finger joints (already coupled).
        meshes_W: the object meshes in the world frame (or ``MeshDistanceField``s of them,
            to reuse across calls).
        table_z: height of the table top [m].
        capsule_resolution: finest axis cell of the capsule search [m].
        box_resolution: finest square edge of the box-face search [m].

    Returns:
        {"objects": (B, O) depths [m], "table": (B,), "max": (B,) the largest of all,
        "table_per_primitive": (B, P), "primitive_names": the P collision names}.
    """
    R_WH, p_WH, q = AsArray(R_WH), AsArray(p_WH), AsArray(q)
    fields = [m if isinstance(m, MeshDistanceField) else MeshDistanceField(m) for m in meshes_W]
    prims = _HandPrimitives(hand, capsule_resolution, box_resolution)
    B, O = len(q), len(fields)
    objects = np.zeros((B, O))
    table = np.zeros((B, len(prims.names)))
    for start in range(0, B, _CHUNK):
        chunk = slice(start, min(B, start + _CHUNK))
        R_WG, p_WG = _PrimitivePoses(hand, prims, R_WH[chunk], p_WH[chunk], q[chunk])
        lowest = (p_WG[..., 2] - np.einsum("bpk,pk->bp", np.abs(R_WG[:, :, 2, :]),
                                           prims.half_extent) - prims.radius)
        table[chunk] = np.maximum(table_z - lowest, 0.0)
        if O:
            objects[chunk] = _ObjectDepths(prims, R_WG, p_WG, fields)
    table_max = table.max(axis=1)
    overall = np.maximum(table_max, objects.max(axis=1)) if O else table_max
    return {"objects": objects, "table": table_max, "max": overall,
            "table_per_primitive": table, "primitive_names": list(prims.names)}


def PenetrationDepth(hand: HandModel, R_WH, p_WH, q,
                     meshes_W: Sequence[trimesh.Trimesh | MeshDistanceField], *,
                     table_z: float = 0.0, capsule_resolution: float = CAPSULE_RESOLUTION,
                     box_resolution: float = BOX_RESOLUTION) -> dict:
    """``BatchPenetrationDepth`` for one grasp.

    Args:
        hand: the hand model.
        R_WH: (3, 3) palm orientation.
        p_WH: (3,) palm position [m].
        q: (22,) finger joints.
        meshes_W: the object meshes in the world frame.
        table_z: height of the table top [m].
        capsule_resolution: see ``BatchPenetrationDepth``.
        box_resolution: see ``BatchPenetrationDepth``.

    Returns:
        {"objects": (O,) depths [m], "table": float, "max": float,
        "table_per_primitive": (P,), "primitive_names": list}.
    """
    out = BatchPenetrationDepth(
        hand, AsArray(R_WH).reshape(1, 3, 3), AsArray(p_WH).reshape(1, 3),
        AsArray(q).reshape(1, -1), meshes_W, table_z=table_z,
        capsule_resolution=capsule_resolution, box_resolution=box_resolution)
    return {"objects": out["objects"][0], "table": float(out["table"][0]),
            "max": float(out["max"][0]), "table_per_primitive": out["table_per_primitive"][0],
            "primitive_names": out["primitive_names"]}


def PN_mm(hand: HandModel, R_WH, p_WH, q,
          meshes_W: Sequence[trimesh.Trimesh | MeshDistanceField], *,
          table_z: float = 0.0) -> float:
    """The paper's PN of one grasp: the deepest hand intrusion into objects or table, in mm.

    Args:
        hand: the hand model.
        R_WH: (3, 3) palm orientation.
        p_WH: (3,) palm position [m].
        q: (22,) finger joints.
        meshes_W: the object meshes in the world frame.
        table_z: height of the table top [m].

    Returns:
        ``1000 * PenetrationDepth(...)["max"]``.
    """
    return 1000.0 * PenetrationDepth(hand, R_WH, p_WH, q, meshes_W, table_z=table_z)["max"]
