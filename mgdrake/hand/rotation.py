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


def MatrixToQuaternionWxyz(R: torch.Tensor) -> torch.Tensor:
    """(B, 3, 3) rotation matrices -> (B, 4) unit quaternions (w, x, y, z), w >= 0."""
    m = R
    w = torch.sqrt((1 + m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]).clamp_min(0)) / 2
    x = torch.sqrt((1 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2]).clamp_min(0)) / 2
    y = torch.sqrt((1 - m[:, 0, 0] + m[:, 1, 1] - m[:, 2, 2]).clamp_min(0)) / 2
    z = torch.sqrt((1 - m[:, 0, 0] - m[:, 1, 1] + m[:, 2, 2]).clamp_min(0)) / 2
    x = torch.copysign(x, m[:, 2, 1] - m[:, 1, 2])
    y = torch.copysign(y, m[:, 0, 2] - m[:, 2, 0])
    z = torch.copysign(z, m[:, 1, 0] - m[:, 0, 1])
    q = torch.stack([w, x, y, z], dim=-1)
    return q / q.norm(dim=-1, keepdim=True)


def QuaternionWxyzToMatrix(q: torch.Tensor) -> torch.Tensor:
    """(B, 4) quaternions (w, x, y, z) -> (B, 3, 3)."""
    q = q / q.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1).reshape(-1, 3, 3)
