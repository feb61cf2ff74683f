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
  object tokens, padded objects masked) and an MLP, all pre-norm and residual;
- with ``surface_features`` (keypoints only), each keypoint token also gets where the nearest
  object surface is (``SurfaceFeatures``), from the objects' dense surface clouds. The object
  tokens summarise shapes at centimetre scale (16 tokens per object), too coarse to put a
  fingertip on a surface: even from small noise the model without it leaves keypoints
  millimetres off (``benchmarks/diffusion_precision.py``).
"""

import math
from dataclasses import dataclass

import torch
from torch import nn

from mgdrake.diffusion.config import DiffusionConfig
from mgdrake.diffusion.ddpm import NoiseSchedule
from mgdrake.diffusion.pointnet2 import PointNet2Encoder
from mgdrake.diffusion.representation import Normaliser
from mgdrake.diffusion.surface import ObjectSurfaces


def TimestepEmbedding(t: torch.Tensor, width: int) -> torch.Tensor:
    """(B,) integer steps -> (B, width) sinusoidal features."""
    half = width // 2
    frequencies = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32) / half)
    angles = t.float()[:, None] * frequencies[None]
    return torch.cat([torch.sin(angles), torch.cos(angles)], dim=1)


# Surface offsets are given in units of 2 cm and clipped at 5 units: a keypoint further than
# 10 cm from every object gets the same features as one at 10 cm.
SURFACE_FEATURE_SCALE_M = 0.02
_SURFACE_FEATURE_CLIP = 5.0
NUM_SURFACE_FEATURES = 5


@dataclass
class ObjectCondition:
    """What the denoiser conditions on, computed once per batch (``EncodeObjects``).

    Attributes:
        tokens: (B, O * M, width) object tokens.
        padding: (B, O * M) key padding mask (True where padded).
        surface: the object slots' surfaces (used only with ``surface_features``).
        mask: (B, O) True for real objects.
    """

    tokens: torch.Tensor
    padding: torch.Tensor
    surface: ObjectSurfaces
    mask: torch.Tensor


@torch.no_grad()
def SurfaceFeatures(keypoints: torch.Tensor, surfaces: ObjectSurfaces,
                    mask: torch.Tensor) -> torch.Tensor:
    """Where the nearest object surface is, for each keypoint.

    The nearest point of all real objects' surfaces; its outward direction is estimated from
    that object's centroid (the training objects are mostly convex), which signs the distance.

    Args:
        keypoints: (B, K, 3) keypoints [m].
        surfaces: the (B, O) object slots' surfaces.
        mask: (B, O) real objects.

    Returns:
        (B, K, 5): the offset to the nearest surface point (3), the distance to it, and the
        signed distance along the estimated outward direction (positive outside), each over
        ``SURFACE_FEATURE_SCALE_M`` and clipped to +-5.
    """
    distance, point = surfaces.Nearest(keypoints)  # (B, K, O), (B, K, O, 3)
    distance = distance.masked_fill(~mask[:, None], float("inf"))
    nearest_distance, which = distance.min(dim=-1)  # (B, K)
    nearest = point.gather(2, which[..., None, None].expand(-1, -1, 1, 3))[:, :, 0]
    centroid = surfaces.Centroids().gather(1, which[..., None].expand(-1, -1, 3))
    outward = nn.functional.normalize(nearest - centroid, dim=-1)
    offset = nearest - keypoints
    signed = -(offset * outward).sum(-1)
    features = torch.cat([offset, nearest_distance[..., None], signed[..., None]], dim=-1)
    return (features / SURFACE_FEATURE_SCALE_M).clamp(-_SURFACE_FEATURE_CLIP,
                                                       _SURFACE_FEATURE_CLIP)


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
        self.surface_in = (nn.Linear(NUM_SURFACE_FEATURES, d.width) if d.surface_features
                           else None)
        # sqrt(alpha_bar_t): x_t / sqrt(alpha_bar_t) is x_0 plus noise, where the surface
        # features are taken. Not saved (it follows from the config).
        self.register_buffer("sqrt_alpha_bars", NoiseSchedule(config.schedule).alpha_bars.sqrt()
                             .float(), persistent=False)
        self.hand_position = nn.Parameter(0.02 * torch.randn(token_shape[0], d.width))
        self.time_mlp = nn.Sequential(nn.Linear(d.width, d.width), nn.GELU(),
                                      nn.Linear(d.width, d.width))
        self.blocks = nn.ModuleList(DenoiserBlock(d.width, d.heads, d.mlp_ratio) for _ in range(d.depth))
        self.out_norm = nn.LayerNorm(d.width)
        self.hand_out = nn.Linear(d.width, token_shape[1])
        nn.init.zeros_(self.hand_out.weight)
        nn.init.zeros_(self.hand_out.bias)

    def EncodeObjects(self, points: torch.Tensor, mask: torch.Tensor, groups=None,
                      surface: ObjectSurfaces | None = None) -> ObjectCondition:
        """The conditioning, computed once per batch (sampling reuses it for every step).

        Args:
            points: (B, O, P, 3) clouds in the canonical frame [m] (padded slots: any values).
            mask: (B, O) bool, True for real objects.
            groups: the clouds' (B * O, ...) ``pointnet2.EncoderGroups``, e.g. from
                ``pointcloud.SelectViews``; computed when None.
            surface: the slots' surfaces for the surface features
                (``ObjectSurfaces.FromBank``); the clouds ``points`` when None.

        Returns:
            The tokens, their padding mask, and the surface clouds.
        """
        B, O, P, _ = points.shape
        tokens = self.encoder((points / self.config.length_scale).reshape(B * O, P, 3), groups)
        M = tokens.shape[1]
        tokens = tokens.reshape(B, O, M, -1)
        if self.object_embedding is not None:
            slots = self.object_embedding.weight[:O]  # (O, E)
            tokens = torch.cat([tokens, slots[None, :, None].expand(B, O, M, -1)], dim=-1)
        padding = (~mask)[:, :, None].expand(B, O, M).reshape(B, O * M)
        return ObjectCondition(tokens=tokens.reshape(B, O * M, -1), padding=padding,
                               surface=(ObjectSurfaces.FromClouds(points) if surface is None
                                        else surface),
                               mask=mask)

    def forward(self, x_t: torch.Tensor, t: torch.Tensor,
                condition: ObjectCondition) -> torch.Tensor:
        """Predicts the noise.

        Args:
            x_t: (B, D) noisy normalised hand vectors.
            t: (B,) int64 diffusion steps (of the trained schedule).
            condition: from ``EncodeObjects``.

        Returns:
            (B, D) predicted noise.
        """
        B = x_t.shape[0]
        h = self.hand_in(x_t.reshape(B, *self.token_shape)) + self.hand_position
        if self.surface_in is not None:
            x0_noisy = x_t / self.sqrt_alpha_bars[t][:, None]
            keypoints = self.normaliser.Denormalise(x0_noisy).float().reshape(B, -1, 3)
            h = h + self.surface_in(SurfaceFeatures(keypoints, condition.surface,
                                                    condition.mask))
        time = self.time_mlp(TimestepEmbedding(t, h.shape[-1]))
        for block in self.blocks:
            h = block(h, time, condition.tokens, condition.padding)
        return self.hand_out(self.out_norm(h)).reshape(B, -1)
