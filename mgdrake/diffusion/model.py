"""The conditional noise predictor: object tokens (PointNet++) and a cross-attention denoiser.

``GraspDiffusionModel`` predicts the DDPM noise of a normalised hand vector given its object
point clouds (paper Sec. II-B, after SceneDiffuser):

- each object's cloud goes through the shared ``PointNet2Encoder`` -> M tokens;
- with ``object_embedding``, a learnable embedding of the object's slot (first, second, ...
  object of the scene) is concatenated to each of its tokens, so tokens of one object share
  an embedding and different objects get different ones. Slots, not object identities: the
  model then applies unchanged to unseen objects (Gen-Geo). Training shuffles the slots;
- the hand vector is split into tokens (31 keypoint tokens of 3, or one token of 31) with a
  learned position embedding; each block adds the timestep embedding, then runs
  self-attention over hand tokens, cross-attention (queries: hand tokens; keys and values:
  object tokens, padded objects masked) and an MLP, all pre-norm and residual.
"""

import math

import torch
from torch import nn

from mgdrake.diffusion.config import DiffusionConfig
from mgdrake.diffusion.pointnet2 import PointNet2Encoder
from mgdrake.diffusion.representation import Normaliser


def TimestepEmbedding(t: torch.Tensor, width: int) -> torch.Tensor:
    """(B,) integer steps -> (B, width) sinusoidal features."""
    half = width // 2
    frequencies = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32) / half)
    angles = t.float()[:, None] * frequencies[None]
    return torch.cat([torch.sin(angles), torch.cos(angles)], dim=1)


class DenoiserBlock(nn.Module):
    """Self-attention over hand tokens, cross-attention to object tokens, MLP."""

    def __init__(self, width: int, heads: int, mlp_ratio: int):
        super().__init__()
        self.time = nn.Linear(width, width)
        self.norm_self = nn.LayerNorm(width)
        self.self_attention = nn.MultiheadAttention(width, heads, batch_first=True)
        self.norm_cross = nn.LayerNorm(width)
        self.cross_attention = nn.MultiheadAttention(width, heads, batch_first=True)
        self.norm_mlp = nn.LayerNorm(width)
        self.mlp = nn.Sequential(nn.Linear(width, mlp_ratio * width), nn.GELU(),
                                 nn.Linear(mlp_ratio * width, width))

    def forward(self, h: torch.Tensor, time: torch.Tensor, objects: torch.Tensor,
                padding: torch.Tensor) -> torch.Tensor:
        h = h + self.time(time)[:, None]
        x = self.norm_self(h)
        h = h + self.self_attention(x, x, x, need_weights=False)[0]
        x = self.norm_cross(h)
        h = h + self.cross_attention(x, objects, objects, key_padding_mask=padding,
                                     need_weights=False)[0]
        return h + self.mlp(self.norm_mlp(h))


class GraspDiffusionModel(nn.Module):
    """eps_theta(x_t, t, object clouds).

    Args:
        config: the checkpoint configuration.
        token_shape: (number of hand tokens, numbers per token) of the representation.
    """

    def __init__(self, config: DiffusionConfig, *, token_shape: tuple[int, int]):
        super().__init__()
        d = config.denoiser
        self.config = config
        self.token_shape = tuple(token_shape)
        embed = d.object_embedding_width if d.object_embedding else 0
        self.encoder = PointNet2Encoder(config.encoder, length_scale=config.length_scale,
                                        out_width=d.width - embed)
        self.object_embedding = nn.Embedding(d.max_objects, embed) if embed else None
        self.normaliser = Normaliser(token_shape[0] * token_shape[1])
        self.hand_in = nn.Linear(token_shape[1], d.width)
        self.hand_position = nn.Parameter(0.02 * torch.randn(token_shape[0], d.width))
        self.time_mlp = nn.Sequential(nn.Linear(d.width, d.width), nn.GELU(),
                                      nn.Linear(d.width, d.width))
        self.blocks = nn.ModuleList(DenoiserBlock(d.width, d.heads, d.mlp_ratio) for _ in range(d.depth))
        self.out_norm = nn.LayerNorm(d.width)
        self.hand_out = nn.Linear(d.width, token_shape[1])
        nn.init.zeros_(self.hand_out.weight)
        nn.init.zeros_(self.hand_out.bias)

    def EncodeObjects(self, points: torch.Tensor, mask: torch.Tensor,
                      groups=None) -> tuple[torch.Tensor, torch.Tensor]:
        """Object tokens, computed once per batch (sampling reuses them for every step).

        Args:
            points: (B, O, P, 3) clouds in the canonical frame [m] (padded slots: any values).
            mask: (B, O) bool, True for real objects.
            groups: the clouds' (B * O, ...) ``pointnet2.EncoderGroups``, e.g. from
                ``pointcloud.SelectViews``; computed when None.

        Returns:
            ``(tokens, padding)``: (B, O * M, width) and the (B, O * M) key padding mask
            (True where padded).
        """
        B, O, P, _ = points.shape
        tokens = self.encoder((points / self.config.length_scale).reshape(B * O, P, 3), groups)
        M = tokens.shape[1]
        tokens = tokens.reshape(B, O, M, -1)
        if self.object_embedding is not None:
            slots = self.object_embedding.weight[:O]  # (O, E)
            tokens = torch.cat([tokens, slots[None, :, None].expand(B, O, M, -1)], dim=-1)
        padding = (~mask)[:, :, None].expand(B, O, M).reshape(B, O * M)
        return tokens.reshape(B, O * M, -1), padding

    def forward(self, x_t: torch.Tensor, t: torch.Tensor, objects: torch.Tensor,
                padding: torch.Tensor) -> torch.Tensor:
        """Predicts the noise.

        Args:
            x_t: (B, D) noisy normalised hand vectors.
            t: (B,) int64 diffusion steps.
            objects, padding: from ``EncodeObjects``.

        Returns:
            (B, D) predicted noise.
        """
        B = x_t.shape[0]
        h = self.hand_in(x_t.reshape(B, *self.token_shape)) + self.hand_position
        time = self.time_mlp(TimestepEmbedding(t, h.shape[-1]))
        for block in self.blocks:
            h = block(h, time, objects, padding)
        return self.hand_out(self.out_norm(h)).reshape(B, -1)
