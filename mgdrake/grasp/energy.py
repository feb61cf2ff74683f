"""Batched torch energies of a multi-object grasp (paper Eq. (1)), defined once.

A grasp is the palm pose (``R_WH``, ``p_WH``), the 22 finger joints ``q`` (coupled by the
caller through ``HandModel.ApplyCoupling``) and, for each object, ``K`` contact points chosen
among the hand's contact candidates (``contact_index``: (B, O, K) candidate indices). Every
term returns a (B,) tensor; ``GraspEnergy`` weights and sums them. Synthesis (annealed
Langevin) and the Drake pre-grasp program both call these functions.

Choices, against the released code (``shared/reference/multigrasp-release.md``):
- Force closure: the release's frictionless proxy ``||G n||^2`` (unit normal forces must
  balance), but with torques about each object's centre of mass, divided by a torque length
  ``rho`` (0.1 m), instead of about the world origin, which mixes the object's distance from
  the origin into the energy. With ``rho`` of a few centimetres the frictionless torque
  balance of three contacts is too strict to reach; 0.1 m keeps torque a secondary term,
  about as in the release, where objects lie within 4 cm of the origin. Grasp quality with
  friction is measured separately (``metrics.Q1``).
- Contacts roll on their capsules (``RolledContacts``): a candidate names a point on a
  capsule's axis, and its contact point is the capsule surface point nearest the object.
- Penetration, exact for the hand's primitives instead of 1974 surface points (DESIGN.md):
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


class GraspObjects:
    """The objects of a scene as torch lookups in the world frame.

    Args:
        specs: one ``ObjectSpec`` per object.
        X_WO: their poses (Drake ``RigidTransform``s).
        dtype: torch dtype.
        device: torch device.
        sdf_spacing: lattice spacing of the signed-distance grids [m].
        torque_length: the force-closure energy's torque scale [m] (see the module docstring).
        surface_points: points sampled on each object's surface for the box penetration.
    """

    def __init__(self, specs, X_WO, *, dtype: torch.dtype = torch.float32,
                 device: torch.device | str = "cpu", sdf_spacing: float = 0.002,
                 torque_length: float = 0.1, surface_points: int = 1024):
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


def ForceClosureError(x_W: torch.Tensor, n_W: torch.Tensor, com_W: torch.Tensor,
                      torque_length: torch.Tensor | float, friction: float = 0.0,
                      iterations: int = 20) -> torch.Tensor:
    """Squared net wrench of unit inward contact forces, with friction if asked.

    Each contact pushes with ``f_j = -n_j + t_j``: a unit normal force plus a tangential
    friction force ``|t_j| <= friction``. With ``friction = 0`` this is the release's
    frictionless proxy ``||G n||^2``; with friction the tangential forces are chosen to
    cancel the net wrench by a few steps of projected gradient descent, unrolled so the
    result stays differentiable. Grasps that only friction can balance then count as
    balanced, as they are physically.

    Args:
        x_W: (B, K, 3) contact points.
        n_W: (B, K, 3) outward unit surface normals at those points.
        com_W: (3,) the object's centre of mass.
        torque_length: the length that turns torques into forces.
        friction: the friction coefficient of the cones.
        iterations: projected-gradient steps for the tangential forces.

    Returns:
        (B,) ``||sum_j f_j||^2 + ||sum_j (x_j - c) x f_j||^2 / rho^2``.
    """
    r = (x_W - com_W) / torque_length

    def Wrench(f):
        return f.sum(dim=1), torch.cross(r, f, dim=-1).sum(dim=1)

    f = -n_W
    if friction > 0:
        K = x_W.shape[1]
        # Step below 1/L for the quadratic in t (L <= 2K(1 + max|r|^2)).
        alpha = 1.0 / (2 * K * (1 + (r * r).sum(-1).amax(1)))[:, None, None]
        t = torch.zeros_like(f)
        for _ in range(iterations):
            force, torque = Wrench(f + t)
            g = 2 * (force[:, None] + torch.cross(torque[:, None].expand_as(r), r, dim=-1))
            g = g - (g * n_W).sum(-1, keepdim=True) * n_W  # stay tangential
            t = t - alpha * g
            t = t * (friction / t.norm(dim=-1, keepdim=True).clamp_min(friction))
        f = f + t
    force, torque = Wrench(f)
    return (force * force).sum(-1) + (torque * torque).sum(-1)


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
        "table", "joint_limits" and "total" (and the details).
    """
    R_WL, p_WL = hand.LinkPoses(R_WH, p_WH, q)
    x, n, d = RolledContacts(hand, objects, R_WL, p_WL, contact_index)
    centres = hand.TransformPoints(R_WL, p_WL, hand.collision_spheres_L)
    radii = hand._t(hand.collision_spheres_L.radius)
    capsule = torch.as_tensor(hand.collision_spheres_L.on_capsule, device=hand.device)
    R_WG, p_WG = hand.boxes.Poses(R_WL, p_WL)
    fc, dist, pen = [], [], []
    for o in range(len(objects)):
        fc.append(ForceClosureError(x[:, o], n[:, o], objects.com_W[o],
                                    objects.torque_length[o], weights.friction))
        dist.append(d[:, o].abs())
        # Capsules (exactly their sphere cover) against the object's distance grid, and the
        # object's surface points against the boxes' analytic distance.
        sphere_depth = torch.relu(radii[capsule] - objects.SignedDistance(o, centres[:, capsule]))
        box_depth = hand.boxes.Penetration(R_WG, p_WG, objects.surface_W[o]).flatten(1)
        pen.append(torch.cat([sphere_depth, box_depth], dim=1))
    fc, dist, pen = torch.stack(fc, 1), torch.stack(dist, 1), torch.stack(pen, 1)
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
