"""Rotation parameterisations shared by synthesis and learning (torch, batched)."""

import torch


def MatrixFromRot6d(r6: torch.Tensor) -> torch.Tensor:
    """(B, 6) two columns of a rotation (Zhou et al. 2019) -> (B, 3, 3) by Gram-Schmidt."""
    a1, a2 = r6[:, :3], r6[:, 3:]
    b1 = a1 / a1.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    a2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = a2 / a2.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    return torch.stack([b1, b2, torch.cross(b1, b2, dim=-1)], dim=-1)


def Rot6dFromMatrix(R: torch.Tensor) -> torch.Tensor:
    """(B, 3, 3) -> (B, 6): the first two columns."""
    return torch.cat([R[:, :, 0], R[:, :, 1]], dim=-1)
