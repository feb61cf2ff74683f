"""Signed-distance grids: exactness on a sphere, gradients, outside extension, disk cache."""

import numpy as np
import torch
import trimesh

from mgdrake.objects.sdf import CachedSdfGrid, MeshSignedDistance, TorchSdf

RADIUS = 0.03


def _sphere() -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=5, radius=RADIUS)


def test_mesh_signed_distance_is_negative_inside():
    d = MeshSignedDistance(_sphere(), np.array([[0, 0, 0], [0.05, 0, 0]]))
    assert d[0] < -0.029 and abs(d[1] - 0.02) < 1e-4


def test_grid_lookup_matches_analytic_sphere_distance_and_normal(tmp_path):
    sdf = TorchSdf(CachedSdfGrid(_sphere(), spacing=0.002, cache_dir=tmp_path),
                   dtype=torch.float64)
    rng = np.random.default_rng(0)
    directions = rng.normal(size=(500, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    radii = rng.uniform(0.01, 0.055, size=(500, 1))
    p = torch.as_tensor(directions * radii)
    d, n = sdf(p), sdf.Normal(p)
    expected = torch.as_tensor(radii[:, 0] - RADIUS)
    # Trilinear interpolation of a 2 mm lattice plus the icosphere's facets: < 0.3 mm.
    assert (d - expected).abs().max() < 3e-4
    assert ((n * torch.as_tensor(directions)).sum(-1) > 0.99).all()


def test_outside_the_lattice_distance_grows_and_points_back():
    sdf = TorchSdf(CachedSdfGrid(_sphere(), spacing=0.004, padding=0.01), dtype=torch.float64)
    p = torch.tensor([[0.5, 0.0, 0.0]], dtype=torch.float64, requires_grad=True)
    d = sdf(p)
    d.sum().backward()
    assert d.item() > 0.45 and p.grad[0, 0] > 0.9
    assert sdf.Normal(p.detach())[0, 0] > 0.99


def test_cache_is_reused(tmp_path):
    a = CachedSdfGrid(_sphere(), spacing=0.004, cache_dir=tmp_path)
    files = list((tmp_path / "sdf").glob("*.npz"))
    b = CachedSdfGrid(_sphere(), spacing=0.004, cache_dir=tmp_path)
    assert len(files) == 1 and np.array_equal(a.values, b.values)
    files[0].write_bytes(b"corrupt")
    c = CachedSdfGrid(_sphere(), spacing=0.004, cache_dir=tmp_path)
    assert np.array_equal(a.values, c.values)
