"""Batched, differentiable forward kinematics in torch for a URDF tree.

The tree comes from ``mgdrake.hand.urdf.LoadUrdf``. Every revolute or prismatic joint is a
coordinate (mimic joints included: the coupling is applied by the caller, in
``HandModel``), so the same class serves the hand and the arm.
"""

import numpy as np
import torch

from mgdrake.hand.urdf import UrdfModel


def _Skew(axes: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) cross-product matrices of (..., 3) vectors."""
    x, y, z = axes.unbind(-1)
    zero = torch.zeros_like(x)
    return torch.stack([torch.stack([zero, -z, y], -1), torch.stack([z, zero, -x], -1),
                        torch.stack([-y, x, zero], -1)], -2)


def AxisAngleToMatrix(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula for unit axes (..., 3) and batched angles (B, ...) -> (B, ..., 3, 3).

    One fixed axis (3,) with angles (B,), or J axes (J, 3) with angles (B, J), all at once.
    """
    K = _Skew(axis)
    s = torch.sin(angle)[..., None, None]
    c = torch.cos(angle)[..., None, None]
    eye = torch.eye(3, dtype=axis.dtype, device=axis.device)
    return eye + s * K + (1 - c) * (K @ K)


class TreeKinematics:
    """Forward kinematics of a URDF tree, relative to its root link.

    Args:
        model: the parsed URDF.
        dtype: torch dtype of all outputs.
        device: torch device.
    """

    def __init__(self, model: UrdfModel, *, dtype: torch.dtype = torch.float32,
                 device: torch.device | str = "cpu"):
        self.model = model
        self.dtype = dtype
        self.device = torch.device(device)
        self.joint_names = [j.name for j in model.joints if j.type in ("revolute", "prismatic")]
        self.link_names = [model.root] + [j.child for j in model.topological]
        self.link_index = {name: i for i, name in enumerate(self.link_names)}
        self._plan = []
        coordinate = {name: i for i, name in enumerate(self.joint_names)}
        revolute = [j for j in model.topological if j.type == "revolute"]
        # Every revolute joint's rotation comes from one batched Rodrigues evaluation.
        self._revolute_coordinates = torch.as_tensor(
            [coordinate[j.name] for j in revolute], dtype=torch.long, device=self.device)
        self._revolute_axes = torch.as_tensor(np.array([j.axis for j in revolute]).reshape(-1, 3),
                                              dtype=dtype, device=self.device)
        slot = {j.name: i for i, j in enumerate(revolute)}
        for j in model.topological:
            self._plan.append((
                self.link_index[j.parent], self.link_index[j.child], j.type,
                coordinate.get(j.name), slot.get(j.name),
                torch.as_tensor(j.X_PJ[:3, :3], dtype=dtype, device=self.device),
                torch.as_tensor(j.X_PJ[:3, 3], dtype=dtype, device=self.device),
                torch.as_tensor(j.axis, dtype=dtype, device=self.device)))

    def LinkPoses(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Poses of every link in the root frame.

        Args:
            q: (B, n) joint coordinates in ``joint_names`` order.

        Returns:
            R_RL (B, L, 3, 3) and p_RL (B, L, 3), links in ``link_names`` order.
        """
        B = q.shape[0]
        eye = torch.eye(3, dtype=self.dtype, device=self.device).expand(B, 3, 3)
        R = [eye] + [None] * (len(self.link_names) - 1)
        p = [torch.zeros(B, 3, dtype=self.dtype, device=self.device)] + \
            [None] * (len(self.link_names) - 1)
        R_joint = AxisAngleToMatrix(self._revolute_axes, q[:, self._revolute_coordinates])
        for parent, child, kind, k, r, R_PJ, p_PJ, axis in self._plan:
            R_WP, p_WP = R[parent], p[parent]
            R_WJ = R_WP @ R_PJ
            p_child = p_WP + R_WP @ p_PJ
            if kind == "revolute":
                R_child = R_WJ @ R_joint[:, r]
            elif kind == "prismatic":
                R_child = R_WJ
                p_child = p_child + (R_WJ @ axis) * q[:, k:k + 1]
            else:
                R_child = R_WJ
            R[child], p[child] = R_child, p_child
        return torch.stack(R, dim=1), torch.stack(p, dim=1)


def AsTensor(x, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """Converts array-likes to a tensor without copying tensors that already match."""
    if isinstance(x, torch.Tensor):
        return x.to(dtype=dtype, device=device)
    return torch.as_tensor(np.asarray(x), dtype=dtype, device=device)
