"""Signed-distance grids of object meshes, and their differentiable torch lookup.

A grid samples the mesh's exact signed distance (open3d ``RaycastingScene``; negative
inside) on a regular lattice in the object frame. Lookups interpolate trilinearly with
``torch.nn.functional.grid_sample``, so distances are differentiable in the query points.
Outside the lattice the distance continues as the border value plus the distance to the
lattice box, which keeps gradients pointing back toward the object. Grids are cached on disk
as ``.npz`` (no pickles), keyed by the mesh hash and the grid parameters.
"""

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import open3d as o3d
import torch
import torch.nn.functional as F
import trimesh

from mgdrake.objects.decompose import DefaultCacheDir
from mgdrake.objects.mesh import MeshHash
from mgdrake.run_dir import AtomicWrite


def MeshSignedDistance(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Exact signed distance from points (N, 3) to a watertight mesh; negative inside."""
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)))
    query = o3d.core.Tensor(np.ascontiguousarray(points, dtype=np.float32))
    return scene.compute_signed_distance(query).numpy().astype(np.float64)


@dataclass(frozen=True)
class SdfGrid:
    """Signed distance sampled on a lattice: ``values[i, j, k]`` at ``origin + spacing * (i, j, k)``."""

    origin: np.ndarray  # (3,) object frame [m]
    spacing: float  # [m]
    values: np.ndarray  # (nx, ny, nz) float32 [m]

    @property
    def upper(self) -> np.ndarray:
        return self.origin + self.spacing * (np.array(self.values.shape) - 1)


def BuildSdfGrid(mesh: trimesh.Trimesh, *, spacing: float = 0.002,
                 padding: float = 0.03) -> SdfGrid:
    """Samples the mesh's signed distance on a lattice covering its bounds plus ``padding``."""
    lo = mesh.bounds[0] - padding
    n = np.ceil((mesh.bounds[1] + padding - lo) / spacing).astype(int) + 1
    axes = [lo[i] + spacing * np.arange(n[i]) for i in range(3)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    values = MeshSignedDistance(mesh, points).reshape(n).astype(np.float32)
    return SdfGrid(lo, float(spacing), values)


def CachedSdfGrid(mesh: trimesh.Trimesh, *, spacing: float = 0.002, padding: float = 0.03,
                  cache_dir: Path | None = None) -> SdfGrid:
    """``BuildSdfGrid`` through an on-disk cache keyed by the mesh hash and parameters."""
    key = MeshHash(mesh, parameters={"sdf_spacing": spacing, "sdf_padding": padding})
    path = Path(cache_dir or DefaultCacheDir()) / "sdf" / f"{key}.npz"
    if path.is_file():
        try:
            with np.load(path, allow_pickle=False) as data:
                return SdfGrid(data["origin"], float(data["spacing"]), data["values"])
        except (OSError, ValueError, KeyError):
            pass  # a corrupt cache entry is rebuilt below
    grid = BuildSdfGrid(mesh, spacing=spacing, padding=padding)
    path.parent.mkdir(parents=True, exist_ok=True)
    # Written atomically, so concurrent runs never read a partial file.
    data = io.BytesIO()
    np.savez(data, origin=grid.origin, spacing=grid.spacing, values=grid.values)
    AtomicWrite(path, data.getvalue())
    return grid


class TorchSdf:
    """Differentiable trilinear lookup in an ``SdfGrid``.

    Args:
        grid: the lattice.
        dtype: torch dtype of distances.
        device: torch device.
    """

    def __init__(self, grid: SdfGrid, *, dtype: torch.dtype = torch.float32,
                 device: torch.device | str = "cpu"):
        self.dtype = dtype
        self.device = torch.device(device)
        # grid_sample indexes the volume as (D, H, W) = (z, y, x).
        volume = torch.as_tensor(grid.values, dtype=dtype, device=self.device)
        self._volume = volume.permute(2, 1, 0)[None, None].contiguous()
        # The gradient lattice makes normals smooth, differentiable functions of position
        # (grid_sample has no second derivative to differentiate a gradient through).
        gradient = np.stack(np.gradient(grid.values.astype(np.float64), grid.spacing))
        self._gradient = torch.as_tensor(gradient, dtype=dtype, device=self.device).permute(
            0, 3, 2, 1)[None].contiguous()
        self.spacing = grid.spacing
        self._lo = torch.as_tensor(grid.origin, dtype=dtype, device=self.device)
        self._hi = torch.as_tensor(grid.upper, dtype=dtype, device=self.device)

    def _Clamp(self, p_O: torch.Tensor):
        p = p_O.reshape(-1, 3).to(self.dtype)
        inside = torch.maximum(torch.minimum(p, self._hi), self._lo)
        normalized = 2 * (inside - self._lo) / (self._hi - self._lo) - 1
        return p, inside, normalized[None, None, None]

    def __call__(self, p_O: torch.Tensor) -> torch.Tensor:
        """Signed distance at points (..., 3) in the object frame; returns (...)."""
        p, inside, grid = self._Clamp(p_O)
        d = F.grid_sample(self._volume, grid, mode="bilinear", padding_mode="border",
                          align_corners=True)
        return (d.reshape(-1) + (p - inside).norm(dim=-1)).reshape(p_O.shape[:-1])

    def Normal(self, p_O: torch.Tensor) -> torch.Tensor:
        """Unit outward normal (the normalised distance gradient) at points (..., 3)."""
        p, inside, grid = self._Clamp(p_O)
        g = F.grid_sample(self._gradient, grid, mode="bilinear", padding_mode="border",
                          align_corners=True).reshape(3, -1).T
        # Outside the lattice the distance grows along the offset from it.
        g = g + (p - inside) / self.spacing
        return (g / g.norm(dim=-1, keepdim=True).clamp_min(1e-12)).reshape(p_O.shape)
