"""Batched torch energies of a multi-object grasp (paper Eq. (1)), defined once.

A grasp is the palm pose (``R_WH``, ``p_WH``), the 22 finger joints ``q`` (coupled by the
caller through ``HandModel.ApplyCoupling``) and, for each object, ``K`` contact points chosen
among the hand's contact candidates (``contact_index``: (B, O, K) candidate indices). Every
term returns a (B,) tensor; ``GraspEnergy`` weights and sums them. Synthesis (annealed
Langevin) and the Drake pre-grasp program both call these functions.

Choices, against the released code (``shared/reference/multigrasp-release.md``):
- Force closure: the release's frictionless proxy ``||G n||^2`` (unit normal forces must
  balance), but with torques about each object's centre of mass and divided by a torque
  length ``rho`` (half the object's extent), instead of about the world origin. Torque about
  the world origin mixes the hand's distance from the origin into the energy; about the
  COM, a unit force at distance ``rho`` weighs as much as a unit net force, on every object.
- Penetration: the hand's collision spheres (capsules and boxes covered by spheres, about
  140) against each object's signed-distance grid: ``relu(r - sdf(c))``, a depth in metres,
  instead of 1974 surface points: 10x fewer queries for the same geometry (DESIGN.md).
- Self-penetration: the same spheres, only on the link pairs the model lets collide.
- Table: ``relu(r - c_z)`` for every sphere.
"""

from dataclasses import dataclass

import numpy as np
import torch

from mgdrake.hand.hand_model import HandModel
from mgdrake.objects.sdf import CachedSdfGrid, TorchSdf


@dataclass
class EnergyWeights:
    """Weights of the energy terms (release stage-1 defaults, see the module docstring)."""

    force_closure: float = 1.0
    contact_distance: float = 10.0
    penetration: float = 10.0
    self_penetration: float = 10.0
    table: float = 10.0
    joint_limits: float = 10.0


class GraspObjects:
    """The objects of a scene as torch lookups in the world frame.

    Args:
        specs: one ``ObjectSpec`` per object.
        X_WO: their poses (Drake ``RigidTransform``s).
        dtype: torch dtype.
        device: torch device.
        sdf_spacing: lattice spacing of the signed-distance grids [m].
    """

    def __init__(self, specs, X_WO, *, dtype: torch.dtype = torch.float32,
                 device: torch.device | str = "cpu", sdf_spacing: float = 0.002):
        self.names = [s.name for s in specs]
        self.sdfs = [TorchSdf(CachedSdfGrid(s.LoadMesh(), spacing=sdf_spacing), dtype=dtype,
                              device=device) for s in specs]
        self.R_WO = torch.as_tensor(np.stack([X.rotation().matrix() for X in X_WO]),
                                    dtype=dtype, device=device)
        self.p_WO = torch.as_tensor(np.stack([X.translation() for X in X_WO]), dtype=dtype,
                                    device=device)
        # The object frame's origin is its centre of mass (mgdrake.objects convention).
        self.com_W = self.p_WO
        self.torque_length = torch.as_tensor([s.extent / 2 for s in specs], dtype=dtype,
                                             device=device)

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
                      torque_length: torch.Tensor | float) -> torch.Tensor:
    """Net wrench of unit inward normal forces at the contacts, squared.

    Args:
        x_W: (B, K, 3) contact points.
        n_W: (B, K, 3) outward unit surface normals at those points.
        com_W: (3,) the object's centre of mass.
        torque_length: the length that turns torques into forces (e.g. half the extent).

    Returns:
        (B,) ``||sum_j f_j||^2 + ||sum_j (x_j - c) x f_j||^2 / rho^2`` with ``f_j = -n_j``.
    """
    f = -n_W
    force = f.sum(dim=1)
    torque = torch.cross(x_W - com_W, f, dim=-1).sum(dim=1) / torque_length
    return (force * force).sum(-1) + (torque * torque).sum(-1)


def ContactPoints(hand: HandModel, R_WL: torch.Tensor, p_WL: torch.Tensor,
                  contact_index: torch.Tensor) -> torch.Tensor:
    """(B, O, K, 3) world positions of the assigned contact candidates."""
    candidates = hand.TransformPoints(R_WL, p_WL, hand.contact_candidates_L)
    B, O, K = contact_index.shape
    flat = contact_index.reshape(B, O * K, 1).expand(B, O * K, 3)
    return candidates.gather(1, flat).reshape(B, O, K, 3)


def GraspEnergy(hand: HandModel, objects: GraspObjects, R_WH: torch.Tensor, p_WH: torch.Tensor,
                q: torch.Tensor, contact_index: torch.Tensor,
                weights: EnergyWeights = EnergyWeights()) -> dict[str, torch.Tensor]:
    """Every energy term and their weighted sum, each (B,).

    Args:
        hand: the hand model.
        objects: the scene's objects.
        R_WH, p_WH: (B, 3, 3), (B, 3) palm poses.
        q: (B, 22) finger joints (already coupled).
        contact_index: (B, O, K) contact-candidate indices per object.
        weights: the term weights.

    Returns:
        A dict with "force_closure", "contact_distance", "penetration", "self_penetration",
        "table", "joint_limits" and "total".
    """
    R_WL, p_WL = hand.LinkPoses(R_WH, p_WH, q)
    x = ContactPoints(hand, R_WL, p_WL, contact_index)
    centres = hand.TransformPoints(R_WL, p_WL, hand.collision_spheres_L)
    radii = hand._t(hand.collision_spheres_L.radius)
    fc = torch.zeros_like(q[:, 0])
    dist = torch.zeros_like(fc)
    pen = torch.zeros_like(fc)
    for o in range(len(objects)):
        d, n = objects.DistanceAndNormal(o, x[:, o])
        fc = fc + ForceClosureError(x[:, o], n, objects.com_W[o], objects.torque_length[o])
        dist = dist + d.abs().sum(-1)
        pen = pen + torch.relu(radii - objects.SignedDistance(o, centres)).sum(-1)
    i, j = hand.self_collision_sphere_pairs.T
    gap = (centres[:, i] - centres[:, j]).norm(dim=-1) - radii[i] - radii[j]
    terms = {
        "force_closure": fc,
        "contact_distance": dist,
        "penetration": pen,
        "self_penetration": torch.relu(-gap).sum(-1),
        "table": torch.relu(radii - centres[..., 2]).sum(-1),
        "joint_limits": hand.JointLimitViolation(q),
    }
    terms["total"] = sum(getattr(weights, name) * value for name, value in terms.items())
    return terms
