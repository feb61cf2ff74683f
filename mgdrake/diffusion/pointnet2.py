"""PointNet++ set abstraction in pure torch (Qi et al. 2017): no CUDA extensions.

``FarthestPointSample`` and ``BallQuery`` are the two geometric kernels of PointNet++,
written with batched tensor operations so they run on any device. ``PointNet2Encoder``
stacks set-abstraction levels and returns, for each point cloud, the last level's centres
and their features: the object tokens of the denoiser.

Invariance: farthest-point sampling here starts from the point nearest the cloud's centroid
(not from index 0), ball query keeps the nearest neighbours (not the first indices), and
features are max-pooled, so the tokens, as a set, do not depend on the order of the input
points (exactly so unless two points tie in distance).

Sampling and grouping depend only on distances, which rigid motions keep: ``EncoderGroups``
can run once per object cloud in the object's frame, and ``forward`` reuses those indices for
the cloud in any pose. Training and sampling do this (``pointcloud.ObjectViews``), so the
per-step cost is only the shared MLPs.
"""

import torch
from torch import nn

from mgdrake.diffusion.config import EncoderConfig


def FarthestPointSample(points: torch.Tensor, num_samples: int) -> torch.Tensor:
    """Indices of ``num_samples`` points, each the farthest from those chosen before.

    Args:
        points: (B, N, 3) point clouds.
        num_samples: M <= N.

    Returns:
        (B, M) int64 indices into N, distinct within each cloud.
    """
    B, N, _ = points.shape
    if not 0 < num_samples <= N:
        raise ValueError(f"cannot sample {num_samples} of {N} points")
    centroid = points.mean(dim=1, keepdim=True)
    first = ((points - centroid) ** 2).sum(-1).argmin(dim=1)
    chosen = torch.empty(B, num_samples, dtype=torch.long, device=points.device)
    nearest = torch.full((B, N), float("inf"), dtype=points.dtype, device=points.device)
    batch = torch.arange(B, device=points.device)
    current = first
    for m in range(num_samples):
        chosen[:, m] = current
        d = ((points - points[batch, current][:, None]) ** 2).sum(-1)
        nearest = torch.minimum(nearest, d)
        current = nearest.argmax(dim=1)
    return chosen


def BallQuery(points: torch.Tensor, centres: torch.Tensor, radius: float,
              num_neighbours: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The nearest ``num_neighbours`` points within ``radius`` of each centre.

    Args:
        points: (B, N, 3).
        centres: (B, M, 3).
        radius: ball radius.
        num_neighbours: K <= N, neighbours per centre.

    Returns:
        ``(index, valid)``: (B, M, K) indices into N, nearest first, and a (B, M, K) bool
        mask of those within the radius. Slots beyond the ball repeat the nearest point (as
        in PointNet++, so max-pooling is unaffected) and are marked invalid.
    """
    # Exact differences, not cdist's matrix-product form, which loses ~1e-4 near zero.
    d2 = (centres[:, :, None] - points[:, None]).square().sum(-1)  # (B, M, N)
    K = min(num_neighbours, points.shape[1])
    d2_k, index = d2.topk(K, dim=-1, largest=False)
    valid = d2_k <= radius * radius
    index = torch.where(valid, index, index[..., :1])
    return index, valid


def Gather(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``x[b, index[b, ...]]``: (B, N, C) gathered by (B, ...) indices -> (B, ..., C)."""
    B = x.shape[0]
    flat = index.reshape(B, -1)
    out = x.gather(1, flat[..., None].expand(-1, -1, x.shape[-1]))
    return out.reshape(*index.shape, x.shape[-1])


class SetAbstraction(nn.Module):
    """One PointNet++ level: sample centres, group their balls, shared MLP, max-pool.

    Args:
        in_features: feature width of the input points (0 for bare coordinates).
        num_centres: centres kept.
        radius: ball radius (in the encoder's normalised units).
        width: output feature width.
    """

    def __init__(self, *, in_features: int, num_centres: int, radius: float, width: int):
        super().__init__()
        self.num_centres = num_centres
        self.radius = radius
        self.mlp = nn.Sequential(nn.Linear(in_features + 3, width // 2), nn.GELU(),
                                 nn.Linear(width // 2, width), nn.GELU(),
                                 nn.Linear(width, width))

    def forward(self, xyz: torch.Tensor, features: torch.Tensor | None,
                group: tuple[torch.Tensor, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, N, 3), (B, N, C) or None, ``GroupLevel`` output -> (B, M, 3), (B, M, width)."""
        centre_index, index = group
        centres = Gather(xyz, centre_index)
        local = (Gather(xyz, index) - centres[:, :, None]) / self.radius
        grouped = local if features is None else torch.cat([local, Gather(features, index)], -1)
        return centres, self.mlp(grouped).amax(dim=2)


@torch.no_grad()
def GroupLevel(xyz: torch.Tensor, *, num_centres: int, radius: float,
               num_neighbours: int) -> tuple[torch.Tensor, torch.Tensor]:
    """One level's geometry: (B, M) centre indices and (B, M, K) ball indices into N.

    Both depend only on distances, so they hold for the cloud in any rigid frame: they can be
    computed once per object (in its own frame) and reused.
    """
    centre_index = FarthestPointSample(xyz, num_centres)
    index, _ = BallQuery(xyz, Gather(xyz, centre_index), radius, num_neighbours)
    return centre_index, index


def EncoderGroups(xyz: torch.Tensor, config: EncoderConfig, *,
                  length_scale: float) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Every level's ``GroupLevel`` indices for (B, N, 3) points in metres."""
    groups = []
    xyz = xyz / length_scale
    for m, r, k in zip(config.num_centres, config.radii, config.num_neighbours):
        group = GroupLevel(xyz, num_centres=m, radius=r / length_scale, num_neighbours=k)
        groups.append(group)
        xyz = Gather(xyz, group[0])
    return groups


class PointNet2Encoder(nn.Module):
    """Per-object PointNet++ encoder: a point cloud -> a set of tokens.

    Args:
        config: levels, radii and widths (radii in metres).
        length_scale: metres per input unit (inputs are expected divided by it).
        out_width: token width.
    """

    def __init__(self, config: EncoderConfig, *, length_scale: float, out_width: int):
        super().__init__()
        self.config = config
        self.length_scale = length_scale
        levels, in_features = [], 0
        for m, r, w in zip(config.num_centres, config.radii, config.widths):
            levels.append(SetAbstraction(in_features=in_features, num_centres=m,
                                         radius=r / length_scale, width=w))
            in_features = w
        self.levels = nn.ModuleList(levels)
        self.project = nn.Linear(in_features, out_width)
        self.position = nn.Sequential(nn.Linear(3, out_width), nn.GELU(),
                                      nn.Linear(out_width, out_width))

    def forward(self, xyz: torch.Tensor,
                groups: list[tuple[torch.Tensor, torch.Tensor]] | None = None) -> torch.Tensor:
        """(B, N, 3) normalised points -> (B, M, out_width) tokens (features + position).

        Args:
            xyz: the clouds, divided by ``length_scale``.
            groups: ``EncoderGroups`` of the same clouds (in any rigid frame); computed here
                when None.
        """
        if groups is None:
            groups = EncoderGroups(xyz * self.length_scale, self.config,
                                   length_scale=self.length_scale)
        features = None
        for level, group in zip(self.levels, groups):
            xyz, features = level(xyz, features, group)
        return self.project(features) + self.position(xyz)
