"""Object point clouds for the encoder: a fixed, seeded surface-point bank per object.

Each object (name and scale) gets ``bank_size`` surface points in its own frame, sampled once
with a seed derived from ``seed`` and the object's name (so adding objects never changes
another object's points). A training example or a sample draws ``num_points`` of them (a
seeded random subset) and maps them into the canonical frame with X_CO. Positions are then
divided by ``length_scale`` for the encoder.
"""

import zlib
from dataclasses import dataclass

import numpy as np
import torch

from mgdrake.diffusion.config import EncoderConfig
from mgdrake.diffusion.pointnet2 import EncoderGroups
from mgdrake.objects import GetObjectSpec, ObjectSpec, ScaleArgument

Groups = list[tuple[torch.Tensor, torch.Tensor]]
from mgdrake.objects.mesh import SampleSurfacePoints


def ObjectKey(name: str, scale: float) -> str:
    """The bank key of an object: its name and scale (different scales, different clouds)."""
    return f"{name}@{float(scale):.6g}"


class ObjectPointBank:
    """Surface points of objects in their frames, sampled on first use and cached.

    Args:
        bank_size: points per object.
        seed: base seed.
    """

    def __init__(self, *, bank_size: int, seed: int):
        self.bank_size = int(bank_size)
        self.seed = int(seed)
        self._points: dict[str, np.ndarray] = {}

    def Points(self, spec: ObjectSpec) -> np.ndarray:
        """(bank_size, 3) points of an object in its frame [m]."""
        key = ObjectKey(spec.name, spec.scale)
        if key not in self._points:
            seed = (self.seed * 1_000_003 + zlib.crc32(key.encode())) % (2**31 - 1)
            self._points[key] = SampleSurfacePoints(spec, self.bank_size, seed=seed)
        return self._points[key]

    def Stack(self, specs: list[ObjectSpec]) -> torch.Tensor:
        """The banks of several objects as one (K, bank_size, 3) float32 tensor."""
        return torch.as_tensor(np.stack([self.Points(s) for s in specs]), dtype=torch.float32)


@dataclass
class ObjectViews:
    """Fixed point subsets of each object's bank with their encoder grouping.

    Attributes:
        subsets: (K, V, P) indices into each bank.
        groups: per encoder level, (K, V, M) centre and (K, V, M, k) ball indices.
    """

    subsets: torch.Tensor
    groups: Groups

    @property
    def num_views(self) -> int:
        return int(self.subsets.shape[1])


def MakeObjectViews(bank: torch.Tensor, *, config: EncoderConfig, length_scale: float,
                    seed: int) -> ObjectViews:
    """``config.views_per_object`` seeded views of each of the K banks (K, S, 3) [m]."""
    K, S, _ = bank.shape
    V, P = config.views_per_object, config.num_points
    generator = torch.Generator().manual_seed(seed)
    subsets = SubsetIndices(K * V, S, P, generator).reshape(K, V, P)
    clouds = bank[torch.arange(K)[:, None, None], subsets].reshape(K * V, P, 3)
    groups = [tuple(g.reshape(K, V, *g.shape[1:]) for g in group)
              for group in EncoderGroups(clouds, config, length_scale=length_scale)]
    return ObjectViews(subsets=subsets, groups=groups)


def SelectViews(views: ObjectViews, bank_index: torch.Tensor,
                view_index: torch.Tensor) -> tuple[torch.Tensor, Groups]:
    """The chosen views of (B, O) object slots: (B, O, P) subsets and (B * O, ...) groups."""
    B, O = bank_index.shape
    groups = [tuple(g[bank_index, view_index].reshape(B * O, *g.shape[2:]) for g in group)
              for group in views.groups]
    return views.subsets[bank_index, view_index], groups


def SpecFor(name: str, scale: float) -> ObjectSpec:
    """The object spec of a dataset entry (registry name or mesh path, with its scale)."""
    return GetObjectSpec(name, scale=ScaleArgument(name, scale))


def SubsetIndices(batch: int, bank_size: int, num_points: int,
                  generator: torch.Generator) -> torch.Tensor:
    """(batch, num_points) random distinct indices into a bank (one subset per row)."""
    return torch.rand(batch, bank_size, generator=generator).argsort(dim=1)[:, :num_points]


def CloudsInFrame(bank: torch.Tensor, bank_index: torch.Tensor, X_CO: torch.Tensor,
                  subset: torch.Tensor) -> torch.Tensor:
    """Object point clouds in the canonical frame.

    Args:
        bank: (K, S, 3) object-frame points of K objects.
        bank_index: (B, O) which bank each object slot uses (any valid index where padded).
        X_CO: (B, O, 4, 4) object poses in the canonical frame.
        subset: (B, O, P) indices into S.

    Returns:
        (B, O, P, 3) points [m].
    """
    p_O = bank[bank_index[..., None], subset]  # (B, O, P, 3)
    R, t = X_CO[..., :3, :3], X_CO[..., :3, 3]
    return torch.einsum("boij,bopj->bopi", R, p_O) + t[:, :, None]
