"""Batched torch energies of a multi-object grasp (paper Eq. (1)), defined once.

A grasp is the palm pose (``R_WH``, ``p_WH``), the 22 finger joints ``q`` (coupled by the
caller through ``HandModel.ApplyCoupling``) and, for each object, ``K`` contact points chosen
among the hand's contact candidates (``contact_index``: (B, O, K) candidate indices). Every
term returns a (B,) tensor; ``GraspEnergy`` weights and sums them. Synthesis (annealed
Langevin) and the Drake pre-grasp program both call these functions.

Choices, against the paper's released DFC code:
- Force closure: the release's frictionless proxy ``||G n||^2`` (unit normal forces must
  balance), but with torques about each object's centre of mass, divided by a torque length
  ``rho`` (0.1 m), instead of about the world origin, which mixes the object's distance from
  the origin into the energy. With ``rho`` of a few centimetres the frictionless torque
  balance of three contacts is too strict to reach; 0.1 m keeps torque a secondary term,
  about as in the release, where objects lie within 4 cm of the origin. Grasp quality with
  friction is measured separately (``metrics.Q1``).
- Optional, off by default (``EnergyWeights``): Q1's own torque length (half each object's
  extent) in the force-closure term, and a wrench-margin term (``WrenchMarginEnergy``) that
  asks the hull of Q1's friction-cone wrenches to reach a margin along fixed 6-D
  directions, a differentiable upper bound of Q1 >= margin. The unit balance above can sit
  with zero energy on the cone boundary, where Q1 is 0; the margin term cannot.
- Contacts roll on their capsules (``RolledContacts``): a candidate names a point on a
  capsule's axis, and its contact point is the capsule surface point nearest the object.
- Penetration, exact for the hand's primitives instead of 1974 surface points:
  each capsule is the union of spheres along its axis, so ``relu(r - sdf(c))`` over those
  ~100 spheres against each object's distance grid is its penetration depth; the three
  boxes (palm, little-finger metacarpal) are tested the other way round, the object's
  surface points against the box's analytic signed distance.
- Self-penetration: a sphere cover of all primitives, on the link pairs the model lets
  collide.
- Table: ``relu(r - c_z)`` for the capsule spheres and the lowest corner of each box.
"""

from dataclasses import dataclass

import numpy as np
import torch

from mgdrake.hand.hand_model import HandModel
from mgdrake.objects.mesh import SampleSurfacePoints
from mgdrake.objects.sdf import CachedSdfGrid, TorchSdf


@dataclass
class EnergyWeights:
    """Weights of the energy terms.

    The release's stage-1 weights, except penetration (10 -> 100): the release sums depths
    over 1974 surface points, we sum over ~140 spheres, so each penetrating millimetre counts
    about ten times less per unit weight.
    """

    force_closure: float = 1.0
    # Friction coefficient of the force-closure energy's cones: half the 0.5 that Q1
    # measures with, so a balanced grasp keeps a margin inside Q1's cones (with 0.5 the
    # energy settled on the cone boundary, where Q1 is 0; measured on duck + cube).
    friction: float = 0.25
    contact_distance: float = 10.0
    penetration: float = 100.0
    self_penetration: float = 100.0
    table: float = 100.0
    joint_limits: float = 10.0
    # Torques of the force-closure term over half each object's extent (Q1's torque
    # length) instead of ``GraspObjects.torque_length`` (0.1 m). Off: the current dataset.
    q1_torque_length: bool = False
    # Weight of the wrench-margin term (``WrenchMarginEnergy``); 0 leaves it out (and out of
    # the returned terms), as the current dataset was made.
    wrench_margin: float = 0.0
    # The margin it asks for, in Q1's units (an ideal three-finger sphere grasp has 0.28).
    wrench_margin_target: float = 0.25
    # Friction coefficient of its cones: Q1's 0.5.
    wrench_margin_friction: float = 0.5


class GraspObjects:
    """The objects of a scene as torch lookups in the world frame.

    Args:
        specs: one ``ObjectSpec`` per object.
        X_WO: their poses (Drake ``RigidTransform``s).
        dtype: torch dtype.
        device: torch device.
        sdf_spacing: lattice spacing of the signed-distance grids [m].
        torque_length: the force-closure energy's torque scale [m] (see the module docstring).
        surface_points: points sampled on each object's surface for the box penetration
            (256, as in the release: 1024 made synthesis 1.4x slower for as many accepted
            grasps, 60 against 62 on two pairs, with exact PN 0.68 against 0.72 mm;
            benchmarks/RESULTS.md. A curved surface between samples about 8 mm apart
            bulges about 0.3 mm into a flat palm).
    """

    def __init__(self, specs, X_WO, *, dtype: torch.dtype = torch.float32,
                 device: torch.device | str = "cpu", sdf_spacing: float = 0.002,
                 torque_length: float = 0.1, surface_points: int = 256):
        self.names = [s.name for s in specs]
        self.sdfs = [TorchSdf(CachedSdfGrid(s.LoadMesh(), spacing=sdf_spacing), dtype=dtype,
                              device=device) for s in specs]
        self.R_WO = torch.as_tensor(np.stack([X.rotation().matrix() for X in X_WO]),
                                    dtype=dtype, device=device)
        self.p_WO = torch.as_tensor(np.stack([X.translation() for X in X_WO]), dtype=dtype,
                                    device=device)
        # The object frame's origin is its centre of mass (mgdrake.objects convention).
        self.com_W = self.p_WO
        self.extent = torch.as_tensor([s.extent for s in specs], dtype=dtype, device=device)
        self.torque_length = torch.full((len(specs),), torque_length, dtype=dtype, device=device)
        # Surface points, for the hand's boxes: their exact (analytic) signed distance.
        self.surface_W = [
            torch.as_tensor(SampleSurfacePoints(s, surface_points, seed=0) @ X.rotation().matrix().T
                            + X.translation(), dtype=dtype, device=device)
            for s, X in zip(specs, X_WO)]

    def __len__(self) -> int:
        return len(self.sdfs)

    def SignedDistance(self, o: int, p_W: torch.Tensor) -> torch.Tensor:
        """Signed distance of world points (..., 3) to object ``o``."""
        p_O = (p_W - self.p_WO[o]) @ self.R_WO[o]
        return self.sdfs[o](p_O)

    def DistanceAndNormal(self, o: int, p_W: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Signed distance and outward unit normal (world frame) at world points."""
        p_O = (p_W - self.p_WO[o]) @ self.R_WO[o]
        return self.sdfs[o](p_O), self.sdfs[o].Normal(p_O) @ self.R_WO[o].T


def _FrictionForces(r: torch.Tensor, n_W: torch.Tensor, friction: float,
                    iterations: int) -> torch.Tensor:
    """(B, K, 3) tangential forces ``|t_j| <= friction`` that lower the net wrench of
    ``-n_j + t_j``: ``iterations`` projected-gradient steps from zero.

    Args:
        r: (B, K, 3) contact points relative to the centre of mass, over the torque length.
        n_W: (B, K, 3) outward unit normals.
        friction: the friction coefficient of the cones.
        iterations: the projected-gradient steps.
    """
    f = -n_W
    K = r.shape[1]
    # Step below 1/L for the quadratic in t (L <= 2K(1 + max|r|^2)).
    alpha = 1.0 / (2 * K * (1 + (r * r).sum(-1).amax(1)))[:, None, None]
    t = torch.zeros_like(f)
    for _ in range(iterations):
        force, torque = _Wrench(r, f + t)
        g = 2 * (force[:, None] + torch.cross(torque[:, None].expand_as(r), r, dim=-1))
        g = g - (g * n_W).sum(-1, keepdim=True) * n_W  # stay tangential
        t = t - alpha * g
        t = t * (friction / t.norm(dim=-1, keepdim=True).clamp_min(friction))
    return t


def _Wrench(r: torch.Tensor, f: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, 3) net force and (B, 3) net torque over the torque length of forces (B, K, 3)."""
    return f.sum(dim=1), torch.cross(r, f, dim=-1).sum(dim=1)


def ForceClosureEnergy(x_W: torch.Tensor, n_W: torch.Tensor, com_W: torch.Tensor,
                       torque_length: torch.Tensor | float, friction: float = 0.0,
                       iterations: int = 20, *, unrolled: bool = True) -> torch.Tensor:
    """Squared net wrench of unit inward contact forces, with friction if asked.

    Each contact pushes with ``f_j = -n_j + t_j``: a unit normal force plus a tangential
    friction force ``|t_j| <= friction``. With ``friction = 0`` this is the release's
    frictionless proxy ``||G n||^2``; with friction the tangential forces are chosen to
    cancel the net wrench by a few steps of projected gradient descent
    (``_FrictionForces``). Grasps that only friction can balance then count as balanced,
    as they are physically.

    The gradient, with friction: ``unrolled`` differentiates through the descent steps, the
    exact gradient of the value returned (the Drake program's default: SNOPT expects exact
    gradients). Otherwise the steps run without autograd and the energy is differentiated
    at the forces they found, held in their tangent planes (envelope theorem, as in
    ``WrenchMarginEnergy``): the same value, and the gradient of the minimum over the
    forces where the steps have converged (synthesis: its backward no longer walks the
    steps; benchmarks/RESULTS.md, "First speed-up").

    Args:
        x_W: (B, K, 3) contact points.
        n_W: (B, K, 3) outward unit surface normals at those points.
        com_W: (3,) the object's centre of mass (or one per batch row, (B, 1, 3)).
        torque_length: the length that turns torques into forces (or (B, 1, 1)).
        friction: the friction coefficient of the cones.
        iterations: projected-gradient steps for the tangential forces.
        unrolled: differentiate through the steps (above).

    Returns:
        (B,) ``||sum_j f_j||^2 + ||sum_j (x_j - c) x f_j||^2 / rho^2``.
    """
    r = (x_W - com_W) / torque_length
    f = -n_W
    if friction > 0 and unrolled:
        f = f + _FrictionForces(r, n_W, friction, iterations)
    elif friction > 0:
        with torch.no_grad():
            t = _FrictionForces(r.detach(), n_W.detach(), friction, iterations)
        # Held in the moving tangent plane: t - (t . n - t . n0) n is t itself here, and
        # its first-order change keeps it tangent (and of the same length) as n moves, so
        # the derivative is that of a feasible path through the minimiser.
        drift = (t * n_W).sum(-1, keepdim=True) - (t * n_W.detach()).sum(-1, keepdim=True)
        f = f + (t - drift * n_W)
    force, torque = _Wrench(r, f)
    return (force * force).sum(-1) + (torque * torque).sum(-1)


def MarginDirections(dtype: torch.dtype = torch.float64,
                     device: torch.device | str = "cpu") -> torch.Tensor:
    """(28, 6) unit starting directions of ``WrenchMarginEnergy``'s search: the 12 axis
    directions and 16 of the 64 diagonal ones (sign patterns over sqrt(6))."""
    axes = torch.cat([torch.eye(6), -torch.eye(6)])
    signs = torch.tensor([[1.0 if (i >> k) & 1 else -1.0 for k in range(6)]
                          for i in range(0, 64, 4)])
    return torch.cat([axes, signs / np.sqrt(6)]).to(dtype=dtype, device=device)


def ConeWrenches(x_W: torch.Tensor, n_W: torch.Tensor, com_W: torch.Tensor,
                 torque_length: torch.Tensor | float, *, friction: float = 0.5,
                 num_edges: int = 8) -> torch.Tensor:
    """(B, K * num_edges, 6) wrenches of the linearised friction cones, as Q1 builds them.

    The torch twin of ``metrics.ContactWrenches`` (same edges, same tangent basis): each
    edge ``f = -n + friction (cos a t1 + sin a t2)`` gives ``[f; (x - c) x f / rho]``.
    """
    inward = -n_W
    helper = torch.where(inward[..., :1].abs() < 0.9,
                         inward.new_tensor([1.0, 0.0, 0.0]), inward.new_tensor([0.0, 1.0, 0.0]))
    t1 = torch.linalg.cross(inward, helper)
    t1 = t1 / t1.norm(dim=-1, keepdim=True)
    t2 = torch.linalg.cross(inward, t1)
    angle = 2 * np.pi * torch.arange(num_edges, dtype=x_W.dtype, device=x_W.device) / num_edges
    f = inward[:, :, None] + friction * (torch.cos(angle)[:, None] * t1[:, :, None]
                                         + torch.sin(angle)[:, None] * t2[:, :, None])
    r = ((x_W - com_W) / torque_length)[:, :, None].expand_as(f)
    return torch.cat([f, torch.linalg.cross(r, f)], dim=-1).flatten(1, 2)


def _WeakDirections(w: torch.Tensor, u: torch.Tensor, *, steps: int,
                    polish: int) -> torch.Tensor:
    """Local minimisers on the unit sphere of the support ``h(u) = max_j w_j . u``.

    Projected gradient steps on a soft maximum (temperature 0.02), then ``polish`` facet
    steps: the hyperplane ``a . w = 1`` through the 6 wrenches supporting ``u`` gives the
    candidate ``a / |a|``, kept where it lowers the support. No autograd.

    Args:
        w: (B, M, 6) wrenches.
        u: (B, D, 6) unit starting directions.
        steps, polish: iterations of each stage.

    Returns:
        (B, D, 6) unit directions.
    """
    with torch.no_grad():
        w = w.detach()
        for _ in range(steps):
            g = torch.softmax(u @ w.transpose(1, 2) / 0.02, dim=-1) @ w
            u = u - 0.2 * (g - (g * u).sum(-1, keepdim=True) * u)
            u = u / u.norm(dim=-1, keepdim=True)
        h = (u @ w.transpose(1, 2)).amax(-1)
        eye = 1e-9 * torch.eye(6, dtype=w.dtype, device=w.device)
        for _ in range(polish):
            top = (u @ w.transpose(1, 2)).topk(6, dim=-1).indices  # (B, D, 6)
            W6 = w[:, None].expand(-1, u.shape[1], -1, -1).gather(
                2, top[..., None].expand(-1, -1, -1, 6))
            a = torch.linalg.solve_ex(W6 + eye, torch.ones_like(W6[..., :1]))[0][..., 0]
            candidate = a / a.norm(dim=-1, keepdim=True)
            h_candidate = (candidate @ w.transpose(1, 2)).amax(-1)
            better = torch.isfinite(h_candidate) & (h_candidate < h)
            u = torch.where(better[..., None], candidate, u)
            h = torch.where(better, h_candidate, h)
    return u


def WrenchMarginEnergy(x_W: torch.Tensor, n_W: torch.Tensor, com_W: torch.Tensor,
                       torque_length: torch.Tensor | float, *, margin: float,
                       friction: float = 0.5, num_edges: int = 8, search_steps: int = 8,
                       polish_steps: int = 2,
                       directions: torch.Tensor | None = None) -> torch.Tensor:
    """How far the grasp's wrench hull falls short of a margin in its weakest directions.

    The wrenches are Q1's (``ConeWrenches``). Q1 is ``min_u h(u)`` over unit 6-D directions
    ``u`` of the support ``h(u) = max_j w_j . u`` (the distance from the origin to the
    hull's nearest facet, when the origin is inside). From each fixed start
    (``MarginDirections``) a local search (``_WeakDirections``) finds a weak direction
    ``u_d``; the term is the mean of ``relu(margin - h(u_d))^2``, differentiated through the
    wrenches only (envelope theorem: the directions are minimisers). It is zero when
    Q1 >= margin and, unlike the balance of unit normal forces, positive for a grasp that
    balances only on its cones' boundary. A local search can miss the weakest direction
    (measured on random 3- and 4-contact sets: ``h(u_d)`` exceeds Q1 by 0.03-0.05 on
    average), so the zero set holds grasps with Q1 somewhat below the margin: a proxy to
    optimise, not a measurement.

    Args:
        x_W: (B, K, 3) contact points.
        n_W: (B, K, 3) outward unit surface normals there.
        com_W: (3,) the object's centre of mass.
        torque_length: ``rho`` [m] (Q1 uses half the object's extent).
        margin: the wanted Q1 (dimensionless).
        friction: friction coefficient of the cones (Q1's 0.5).
        num_edges: edges per cone (Q1's 8).
        search_steps, polish_steps: iterations of the direction search.
        directions: (D, 6) unit starting directions; ``MarginDirections()`` when None.

    Returns:
        (B,) mean over the directions of ``relu(margin - h(u_d))^2``.
    """
    if directions is None:
        directions = MarginDirections(x_W.dtype, x_W.device)
    w = ConeWrenches(x_W, n_W, com_W, torque_length, friction=friction, num_edges=num_edges)
    u = _WeakDirections(w, directions.expand(len(w), -1, -1).clone(), steps=search_steps,
                        polish=polish_steps)
    support = (u @ w.transpose(1, 2)).amax(-1)  # (B, D)
    return torch.relu(margin - support).square().mean(-1)


def ContactPoints(hand: HandModel, R_WL: torch.Tensor, p_WL: torch.Tensor,
                  contact_index: torch.Tensor) -> torch.Tensor:
    """(B, O, K, 3) world positions of the assigned contact candidates (as listed, unrolled)."""
    return _Gather(hand.TransformPoints(R_WL, p_WL, hand.contact_candidates_L), contact_index)


def _Gather(points: torch.Tensor, contact_index: torch.Tensor) -> torch.Tensor:
    B, O, K = contact_index.shape
    flat = contact_index.reshape(B, O * K, 1).expand(B, O * K, points.shape[-1])
    return points.gather(1, flat).reshape(B, O, K, points.shape[-1])


def RolledContacts(hand: HandModel, objects: GraspObjects, R_WL: torch.Tensor,
                   p_WL: torch.Tensor, contact_index: torch.Tensor):
    """Where each assigned contact touches its object, with the contact rolling on its capsule.

    A capsule candidate stands for its axis point ``c`` (the listed point minus one radius
    along its normal); its contact point is the capsule's surface point nearest the object,
    ``x = c - r n(c)``, and its distance is ``sdf(c) - r``. A contact then touches exactly
    when its capsule does, so contact and non-penetration do not fight (they do for fixed
    surface points, which touch only if the finger also turns the right way). Palm points
    (radius 0) stay where they are.

    Returns:
        x_W (B, O, K, 3) contact points, n_W (B, O, K, 3) the object's outward normals there,
        d (B, O, K) signed distances to the object [m].
    """
    centres = hand.TransformPoints(R_WL, p_WL, hand.contact_centres_L)
    c = _Gather(centres, contact_index)
    r = hand._t(hand.contact_centres_L.radius)[contact_index]
    x, n, d = [], [], []
    for o in range(len(objects)):
        d_c, n_c = objects.DistanceAndNormal(o, c[:, o])
        x.append(c[:, o] - r[:, o, :, None] * n_c)
        n.append(n_c)
        d.append(d_c - r[:, o])
    return torch.stack(x, 1), torch.stack(n, 1), torch.stack(d, 1)


def _ForceClosureOfEachObject(objects: GraspObjects, x: torch.Tensor, n: torch.Tensor,
                              weights: EnergyWeights) -> torch.Tensor:
    """(B, O) ``ForceClosureEnergy`` of each object's contacts (B, O, K, 3), all objects in
    one call (its batch dimension is free: one set of ops, not one per object), with the
    envelope gradient (``unrolled=False``: synthesis needs no exact gradient)."""
    B, O, K, _ = x.shape
    rho = objects.extent / 2 if weights.q1_torque_length else objects.torque_length
    fc = ForceClosureEnergy(x.reshape(B * O, K, 3), n.reshape(B * O, K, 3),
                            objects.com_W.repeat(B, 1)[:, None], rho.repeat(B)[:, None, None],
                            weights.friction, unrolled=False)
    return fc.reshape(B, O)


def GraspEnergy(hand: HandModel, objects: GraspObjects, R_WH: torch.Tensor, p_WH: torch.Tensor,
                q: torch.Tensor, contact_index: torch.Tensor,
                weights: EnergyWeights = EnergyWeights(),
                details: bool = False) -> dict[str, torch.Tensor]:
    """Every energy term and their weighted sum, each (B,).

    Args:
        hand: the hand model.
        objects: the scene's objects.
        R_WH, p_WH: (B, 3, 3), (B, 3) palm poses.
        q: (B, 22) finger joints (already coupled).
        contact_index: (B, O, K) contact-candidate indices per object.
        weights: the term weights.
        details: also return the worst case of each term, for filters: "force_closure_max"
            (worst object), "contact_distance_max" (worst object's mean |distance| [m]),
            "penetration_max", "self_penetration_max" and "table_max" (deepest sphere [m]).

    Returns:
        A dict with "force_closure", "contact_distance", "penetration", "self_penetration",
        "table", "joint_limits" and "total" (and the details), and "wrench_margin" when
        its weight is not 0.
    """
    R_WL, p_WL = hand.LinkPoses(R_WH, p_WH, q)
    x, n, d = RolledContacts(hand, objects, R_WL, p_WL, contact_index)
    centres = hand.TransformPoints(R_WL, p_WL, hand.collision_spheres_L)
    radii = hand._t(hand.collision_spheres_L.radius)
    capsule = torch.as_tensor(hand.collision_spheres_L.on_capsule, device=hand.device)
    R_WG, p_WG = hand.boxes.Poses(R_WL, p_WL)
    fc = _ForceClosureOfEachObject(objects, x, n, weights)
    dist = d.abs()
    pen, margin = [], []
    for o in range(len(objects)):
        if weights.wrench_margin:
            margin.append(WrenchMarginEnergy(
                x[:, o], n[:, o], objects.com_W[o], objects.extent[o] / 2,
                margin=weights.wrench_margin_target, friction=weights.wrench_margin_friction))
        # Capsules (exactly their sphere cover) against the object's distance grid, and the
        # object's surface points against the boxes' analytic distance.
        sphere_depth = torch.relu(radii[capsule] - objects.SignedDistance(o, centres[:, capsule]))
        box_depth = hand.boxes.Penetration(R_WG, p_WG, objects.surface_W[o]).flatten(1)
        pen.append(torch.cat([sphere_depth, box_depth], dim=1))
    pen = torch.stack(pen, 1)
    i, j = hand.self_collision_sphere_pairs.T
    self_pen = torch.relu(radii[i] + radii[j] - (centres[:, i] - centres[:, j]).norm(dim=-1))
    table = torch.cat([torch.relu(radii[capsule] - centres[:, capsule, 2]),
                       torch.relu(-hand.boxes.LowestPoints(R_WG, p_WG))], dim=1)
    terms = {
        "force_closure": fc.sum(1),
        "contact_distance": dist.sum((1, 2)),
        "penetration": pen.sum((1, 2)),
        "self_penetration": self_pen.sum(-1),
        "table": table.sum(-1),
        "joint_limits": hand.JointLimitViolation(q),
    }
    if weights.wrench_margin:
        terms["wrench_margin"] = torch.stack(margin, 1).sum(1)
    terms["total"] = sum(getattr(weights, name) * value for name, value in terms.items())
    if details:
        terms.update({
            "force_closure_max": fc.amax(1),
            "contact_distance_max": dist.mean(2).amax(1),
            "penetration_max": pen.flatten(1).amax(1),
            "self_penetration_max": self_pen.amax(1) if self_pen.shape[1] else 0 * fc[:, 0],
            "table_max": table.amax(1),
        })
    return terms
