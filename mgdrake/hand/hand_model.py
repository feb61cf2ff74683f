"""``HandModel``: the Shadow Hand as torch tensors, read from its URDF.

The hand configuration of the project's contracts is the palm pose ``X_WH`` plus the 22
finger joints ``q`` (URDF order, wrist excluded, held at zero). Of those 22, the four
distal joints J0 follow J1 (URDF ``<mimic>``, Drake coupler constraints); the 18
independent ones are ``actuated_finger_joints``. The coupling is applied here and nowhere
else.
"""

from functools import cached_property
from pathlib import Path

import numpy as np
import torch

from mgdrake.errors import ModelError
from mgdrake.hand.kinematics import AsTensor, TreeKinematics
from mgdrake.hand.points import (
    CollisionSpheres,
    LinkPoints,
    LoadPointsFile,
    SurfacePoints,
)
from mgdrake.hand.urdf import LoadUrdf
from mgdrake.robot import HAND_POINTS, HAND_URDF, PALM_LINK, WRIST_JOINTS


class HandModel:
    """Batched torch kinematics and point sets of the right Shadow Hand.

    Args:
        urdf: the hand URDF (default: the package's ``shadow_hand_right.urdf``).
        points_file: keypoints and contact candidates (default: ``hand_points.yaml``).
        dtype: torch dtype for every tensor it returns.
        device: torch device.
    """

    def __init__(self, *, urdf: Path = HAND_URDF, points_file: Path = HAND_POINTS,
                 dtype: torch.dtype = torch.float32, device: torch.device | str = "cpu"):
        self.urdf = LoadUrdf(urdf)
        self.dtype = dtype
        self.device = torch.device(device)
        self.kinematics = TreeKinematics(self.urdf, dtype=dtype, device=self.device)
        joints = self.kinematics.joint_names
        missing = [w for w in WRIST_JOINTS if w not in joints]
        if missing or PALM_LINK not in self.kinematics.link_index:
            raise ModelError(f"{urdf} lacks the wrist joints {missing} or the '{PALM_LINK}' link")
        self.finger_joints = [j for j in joints if j not in WRIST_JOINTS]
        finger = {name: i for i, name in enumerate(self.finger_joints)}
        self.couplings = [(finger[j.name], finger[j.mimic[0]], j.mimic[1], j.mimic[2])
                          for j in self.urdf.joints if j.mimic is not None]
        coupled = {c[0] for c in self.couplings}
        self.actuated_finger_joints = [j for i, j in enumerate(self.finger_joints)
                                       if i not in coupled]
        self._actuated_index = torch.tensor([finger[j] for j in self.actuated_finger_joints],
                                            device=self.device)
        limits = np.array([[self.urdf.joint(j).lower, self.urdf.joint(j).upper]
                           for j in self.finger_joints])
        self.lower = self._t(limits[:, 0])
        self.upper = self._t(limits[:, 1])
        self._finger_columns = torch.tensor([joints.index(j) for j in self.finger_joints],
                                            device=self.device)
        self._num_tree_joints = len(joints)
        self.link_names = self.kinematics.link_names
        self.keypoints_L, self.contact_candidates_L = LoadPointsFile(points_file,
                                                                     self.urdf.collisions)
        c = self.contact_candidates_L
        # The rolling centres of the candidates: axis points of their capsules (palm: as is).
        self.contact_centres_L = LinkPoints(c.link, c.p_L - c.radius[:, None] * c.n_L,
                                            c.n_L, radius=c.radius)

    def _t(self, x) -> torch.Tensor:
        return AsTensor(x, self.dtype, self.device)

    @property
    def num_finger_joints(self) -> int:
        return len(self.finger_joints)

    # ----------------------------------------------------------------------------- joints
    def ExpandActuated(self, q_actuated: torch.Tensor) -> torch.Tensor:
        """(B, 18) independent finger joints -> (B, 22), the distal joints following J1."""
        q_actuated = self._t(q_actuated)
        q = torch.zeros(q_actuated.shape[0], self.num_finger_joints, dtype=self.dtype,
                        device=self.device)
        q = q.index_copy(1, self._actuated_index, q_actuated)
        return self.ApplyCoupling(q)

    def ApplyCoupling(self, q: torch.Tensor) -> torch.Tensor:
        """Returns q with every coupled joint set from its leader (differentiable)."""
        q = self._t(q)
        columns = list(q.unbind(dim=1))
        for follower, leader, ratio, offset in self.couplings:
            columns[follower] = ratio * columns[leader] + offset
        return torch.stack(columns, dim=1)

    def Actuated(self, q: torch.Tensor) -> torch.Tensor:
        """(B, 22) -> (B, 18) independent finger joints."""
        return self._t(q).index_select(1, self._actuated_index)

    def ClampToLimits(self, q: torch.Tensor) -> torch.Tensor:
        return torch.maximum(torch.minimum(self._t(q), self.upper), self.lower)

    def JointLimitViolation(self, q: torch.Tensor) -> torch.Tensor:
        """(B,) L1 violation of the finger joint limits, in radians."""
        q = self._t(q)
        return (torch.relu(q - self.upper) + torch.relu(self.lower - q)).sum(dim=1)

    def OpenHand(self, batch: int = 1) -> torch.Tensor:
        """(B, 22) the flat open hand: every finger joint at zero (within every limit)."""
        return self.ClampToLimits(torch.zeros(batch, self.num_finger_joints, dtype=self.dtype,
                                              device=self.device))

    # -------------------------------------------------------------------------- kinematics
    def LinkPoses(self, R_WH: torch.Tensor, p_WH: torch.Tensor, q: torch.Tensor,
                  q_wrist: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """World poses of every link, for a palm pose and finger joints.

        Args:
            R_WH: (B, 3, 3) palm orientation in the world.
            p_WH: (B, 3) palm position in the world.
            q: (B, 22) finger joints (not re-coupled: pass ``ApplyCoupling`` output to
                enforce the coupling).
            q_wrist: (B, 2) WRJ1, WRJ0; zero when omitted.

        Returns:
            R_WL (B, L, 3, 3), p_WL (B, L, 3) in ``link_names`` order.
        """
        R_WH, p_WH, q = self._t(R_WH), self._t(p_WH), self._t(q)
        B = q.shape[0]
        q_tree = torch.zeros(B, self._num_tree_joints, dtype=self.dtype, device=self.device)
        q_tree = q_tree.index_copy(1, self._finger_columns, q)
        if q_wrist is not None:
            wrist_cols = [self.kinematics.joint_names.index(w) for w in WRIST_JOINTS]
            q_tree = q_tree.index_copy(1, torch.tensor(wrist_cols, device=self.device),
                                       self._t(q_wrist))
        R_FL, p_FL = self.kinematics.LinkPoses(q_tree)
        palm = self.kinematics.link_index[PALM_LINK]
        R_FH, p_FH = R_FL[:, palm], p_FL[:, palm]
        # X_WL = X_WH * inv(X_FH) * X_FL
        R_WF = R_WH @ R_FH.transpose(1, 2)
        p_WF = p_WH - (R_WF @ p_FH[..., None])[..., 0]
        R_WL = R_WF[:, None] @ R_FL
        p_WL = p_WF[:, None] + (R_WF[:, None] @ p_FL[..., None])[..., 0]
        return R_WL, p_WL

    def TransformPoints(self, R_WL: torch.Tensor, p_WL: torch.Tensor,
                        points: LinkPoints, normals: bool = False):
        """Maps link-frame points (and normals) to the world: (B, N, 3)."""
        layout = self._Layout(points)
        # One batched product over links with points padded per link, then a gather of the
        # real points: cheaper than gathering a (B, N, 3, 3) rotation per point.
        p_W = (torch.einsum("blij,lmj->blmi", R_WL[:, layout.links], layout.p)
               + p_WL[:, layout.links, None]).flatten(1, 2)[:, layout.index]
        if not normals:
            return p_W
        n_W = torch.einsum("blij,lmj->blmi", R_WL[:, layout.links], layout.n).flatten(1, 2)
        return p_W, n_W[:, layout.index]

    def _Layout(self, points: LinkPoints) -> "_PointLayout":
        cache = self.__dict__.setdefault("_layouts", {})
        if id(points) not in cache:
            cache[id(points)] = (points, _PointLayout(self, points))
        return cache[id(points)][1]

    @cached_property
    def surface_points_L(self) -> LinkPoints:
        """Points on the collision geometry's surface (with outward normals)."""
        return SurfacePoints(self.urdf.collisions)

    @cached_property
    def collision_spheres_L(self) -> LinkPoints:
        """A sphere cover of the collision geometry."""
        return CollisionSpheres(self.urdf.collisions)

    @cached_property
    def self_collision_sphere_pairs(self) -> torch.Tensor:
        """(P, 2) indices of collision-sphere pairs on link pairs the model lets collide."""
        links = self.collision_spheres_L.link
        pairs = [(i, j) for i in range(len(links)) for j in range(i + 1, len(links))
                 if frozenset((links[i], links[j])) in self.urdf.collision_pairs]
        return torch.tensor(pairs, dtype=torch.long, device=self.device).reshape(-1, 2)

    @cached_property
    def boxes(self) -> "HandBoxes":
        """The box collision primitives (palm, little-finger metacarpal) as tensors."""
        return HandBoxes(self)

    def Keypoints(self, R_WH, p_WH, q) -> torch.Tensor:
        """(B, 31, 3) keypoints in the world (the diffusion target)."""
        return self.TransformPoints(*self.LinkPoses(R_WH, p_WH, q), self.keypoints_L)

    def ContactCandidates(self, R_WH, p_WH, q) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, C, 3) contact-candidate points and their outward normals in the world."""
        return self.TransformPoints(*self.LinkPoses(R_WH, p_WH, q), self.contact_candidates_L,
                                    normals=True)

    def SurfacePoints(self, R_WH, p_WH, q) -> torch.Tensor:
        """(B, S, 3) points on the hand's collision surfaces in the world."""
        return self.TransformPoints(*self.LinkPoses(R_WH, p_WH, q), self.surface_points_L)

    def CollisionSpheres(self, R_WH, p_WH, q) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, K, 3) collision-sphere centres in the world and their (K,) radii."""
        centres = self.TransformPoints(*self.LinkPoses(R_WH, p_WH, q), self.collision_spheres_L)
        return centres, self._t(self.collision_spheres_L.radius)


class _PointLayout:
    """A point set regrouped per link and padded, for ``HandModel.TransformPoints``."""

    def __init__(self, hand: HandModel, points: LinkPoints):
        names = sorted(set(points.link), key=hand.kinematics.link_index.get)
        rows = {name: [i for i, l in enumerate(points.link) if l == name] for name in names}
        width = max(len(r) for r in rows.values())
        p = np.zeros((len(names), width, 3))
        n = np.zeros((len(names), width, 3))
        index = np.zeros(len(points), dtype=np.int64)
        for k, name in enumerate(names):
            for m, i in enumerate(rows[name]):
                p[k, m] = points.p_L[i]
                if points.n_L is not None:
                    n[k, m] = points.n_L[i]
                index[i] = k * width + m
        self.links = torch.tensor([hand.kinematics.link_index[l] for l in names],
                                  device=hand.device)
        self.p = hand._t(p)
        self.n = hand._t(n)
        self.index = torch.as_tensor(index, device=hand.device)


class HandBoxes:
    """The hand's box primitives: their links, poses in the link frames and half extents."""

    def __init__(self, hand: HandModel):
        boxes = [c for c in hand.urdf.collisions if c.kind == "box"]
        self.names = [c.name for c in boxes]
        self.links = torch.tensor([hand.kinematics.link_index[c.link] for c in boxes],
                                  device=hand.device)
        self.R_LG = hand._t(np.stack([c.X_LG[:3, :3] for c in boxes]))
        self.p_LG = hand._t(np.stack([c.X_LG[:3, 3] for c in boxes]))
        self.half = hand._t(np.stack([c.size / 2 for c in boxes]))
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        self.corners_G = hand._t(corners)[None] * self.half[:, None]  # (G, 8, 3)

    def Poses(self, R_WL: torch.Tensor, p_WL: torch.Tensor):
        """(B, G, 3, 3), (B, G, 3): the boxes' poses in the world."""
        R = R_WL[:, self.links]
        return R @ self.R_LG, p_WL[:, self.links] + (R @ self.p_LG[..., None])[..., 0]

    def Penetration(self, R_WG: torch.Tensor, p_WG: torch.Tensor,
                    points_W: torch.Tensor) -> torch.Tensor:
        """(B, G, P) depth of world points (P, 3) inside each box (0 outside) [m].

        Few points are ever inside a box, so the depth is found without autograd first and
        recomputed, differentiably, only at the points inside: the dense version spent
        most of the energy's time on the backward pass of zeros.
        """
        B, G = R_WG.shape[:2]
        with torch.no_grad():
            # One GEMM for every (box, point) pair: p_G = R_WG^T (p_W - p_WG).
            rotated = (points_W @ R_WG.permute(2, 0, 1, 3).reshape(3, -1)).reshape(-1, B, G, 3)
            offset = torch.einsum("bgj,bgji->bgi", p_WG, R_WG)
            outside = ((rotated - offset).abs() - self.half).amax(-1)  # (P, B, G)
            inside = (outside < 0).permute(1, 2, 0)
        b, g, p = inside.nonzero(as_tuple=True)
        depth = torch.zeros(inside.shape, dtype=R_WG.dtype, device=R_WG.device)
        if len(b):
            d = self._Depth(R_WG[b, g][:, None], p_WG[b, g][:, None],
                            points_W[p][:, None, None], self.half[g][:, None, None])
            depth = depth.index_put((b, g, p), d[:, 0, 0])
        return depth

    @staticmethod
    def _Depth(R_WG, p_WG, points_W, half):
        """(B, G, P) depth of points (B, G, P, 3) in boxes (B, G) of half extents (B, G, 1, 3)."""
        p_G = torch.einsum("bgji,bgpj->bgpi", R_WG, points_W - p_WG[:, :, None])
        return torch.relu(-(p_G.abs() - half).amax(-1))

    def LowestPoints(self, R_WG: torch.Tensor, p_WG: torch.Tensor) -> torch.Tensor:
        """(B, G) the lowest corner height of each box [m]."""
        corners = p_WG[:, :, None] + torch.einsum("bgij,gkj->bgki", R_WG, self.corners_G)
        return corners[..., 2].amin(-1)
