"""Point-cloud kernels, encoder invariances and palm-direction canonicalisation."""

import numpy as np
import pytest
import torch

from mgdrake.diffusion.canonical import (
    CanonicalFrames,
    Canonicalise,
    DirectionYaw,
    Inverse,
    PalmYaw,
    PoseMatrices,
    PoseVectors,
    SceneCentre,
)
from mgdrake.diffusion.config import EncoderConfig
from mgdrake.diffusion.pointnet2 import (
    BallQuery,
    EncoderGroups,
    FarthestPointSample,
    PointNet2Encoder,
)

AXIS_H = np.array([0.0, 0.0, 1.0])


def _RandomRotations(n, rng):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return PoseMatrices(np.concatenate([np.zeros((n, 3)), q], 1))[:, :3, :3]


def test_farthest_point_sample_picks_distinct_far_points():
    g = torch.Generator().manual_seed(0)
    corners = torch.tensor([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]])
    # 5 tight clusters of 40 points around far-apart corners.
    points = (corners[:, None] + 0.01 * torch.randn(5, 40, 3, generator=g)).reshape(1, -1, 3)
    index = FarthestPointSample(points, 5)[0]
    assert len(set(index.tolist())) == 5
    assert sorted((index // 40).tolist()) == [0, 1, 2, 3, 4]  # one per cluster

    cloud = torch.rand(2, 300, 3, generator=g)
    index = FarthestPointSample(cloud, 30)
    for b in range(2):
        chosen = cloud[b, index[b]]
        assert len(set(index[b].tolist())) == 30
        # Greedy: the m-th point is the farthest (max-min distance) from the first m.
        for m in range(1, 30):
            d = torch.cdist(cloud[b], chosen[:m]).amin(1)
            assert torch.isclose(d[index[b, m]], d.max())


def test_ball_query_respects_radius_and_takes_nearest():
    g = torch.Generator().manual_seed(1)
    points = torch.rand(3, 200, 3, generator=g)
    centres = points[:, :10]
    radius, k = 0.15, 8
    index, valid = BallQuery(points, centres, radius, k)
    assert index.shape == valid.shape == (3, 10, k)
    gathered = torch.stack([points[b, index[b]] for b in range(3)])
    d = (gathered - centres[:, :, None]).norm(dim=-1)
    assert torch.all(d[valid] <= radius + 1e-6)
    # Invalid slots repeat the nearest point (the centre itself, distance 0).
    assert torch.all(d[~valid] < 1e-6)
    full = (centres[:, :, None] - points[:, None]).norm(dim=-1)
    inside = (full <= radius).sum(-1)
    assert torch.equal(valid.sum(-1), inside.clamp(max=k))
    # Valid slots come first and are the nearest points, in increasing distance.
    both = valid[..., 1:] & valid[..., :-1]
    assert torch.all((d[..., 1:] >= d[..., :-1] - 1e-6)[both])
    assert torch.all(valid[..., :-1] | ~valid[..., 1:])
    kth = full.sort(-1).values[..., :k]
    assert torch.allclose(d[valid], kth[valid], atol=1e-6)


def _TinyEncoder():
    config = EncoderConfig(num_points=96, num_centres=[24, 6], radii=[0.02, 0.04],
                           num_neighbours=[8, 8], widths=[16, 32], views_per_object=2)
    torch.manual_seed(0)
    return PointNet2Encoder(config, length_scale=0.1, out_width=24), config


def test_encoder_is_invariant_to_point_order():
    encoder, _ = _TinyEncoder()
    g = torch.Generator().manual_seed(2)
    cloud = 0.03 * torch.randn(2, 96, 3, generator=g)
    permuted = cloud[:, torch.randperm(96, generator=g)]
    with torch.no_grad():
        a, b = encoder(cloud / 0.1), encoder(permuted / 0.1)
    assert torch.allclose(a, b, atol=1e-5)


def test_grouping_is_rigid_invariant_so_views_can_be_precomputed():
    encoder, config = _TinyEncoder()
    g = torch.Generator().manual_seed(3)
    cloud_O = 0.03 * torch.randn(1, 96, 3, generator=g)
    R = torch.as_tensor(_RandomRotations(1, np.random.default_rng(0)), dtype=torch.float32)
    cloud_C = cloud_O @ R[0].T + torch.tensor([0.05, -0.02, 0.03])
    groups_O = EncoderGroups(cloud_O, config, length_scale=0.1)
    groups_C = EncoderGroups(cloud_C, config, length_scale=0.1)
    for (c_O, n_O), (c_C, n_C) in zip(groups_O, groups_C):
        assert torch.equal(c_O, c_C) and torch.equal(n_O, n_C)
    with torch.no_grad():
        assert torch.allclose(encoder(cloud_C / 0.1, groups_O), encoder(cloud_C / 0.1),
                              atol=1e-6)


def test_yaw_canonicalisation_is_invertible_and_aligns_the_palm():
    rng = np.random.default_rng(4)
    N, O = 20, 2
    X_WH = np.tile(np.eye(4), (N, 1, 1))
    X_WH[:, :3, :3] = _RandomRotations(N, rng)
    X_WH[:, :3, 3] = rng.uniform(-0.1, 0.1, (N, 3))
    X_WO = np.tile(np.eye(4), (N, O, 1, 1))
    X_WO[..., :3, :3] = _RandomRotations(N * O, rng).reshape(N, O, 3, 3)
    X_WO[..., :3, 3] = rng.uniform(-0.1, 0.1, (N, O, 3))
    X_WC, X_CH, X_CO = Canonicalise(X_WH, X_WO, AXIS_H)
    assert np.allclose(X_WC @ X_CH, X_WH, atol=1e-12)
    assert np.allclose(X_WC[:, None] @ X_CO, X_WO, atol=1e-12)
    # In C the palm direction points along +x, heights are unchanged, objects centred.
    assert np.allclose(PalmYaw(X_CH[:, :3, :3], AXIS_H), 0.0, atol=1e-9)
    assert np.allclose(X_CH[:, 2, 3], X_WH[:, 2, 3])
    assert np.allclose(X_CO[..., :2, 3].mean(1), 0.0, atol=1e-12)
    # The canonical frame is a pure yaw: its z axis is the world's.
    assert np.allclose(X_WC[:, :3, 2], [0, 0, 1])
    assert np.allclose(Inverse(X_WC) @ X_WC, np.eye(4), atol=1e-12)


def test_desired_palm_direction_is_reproduced():
    d = np.array([-1.0, 2.0, -0.7])
    X_WC = CanonicalFrames(SceneCentre(np.zeros((1, 1, 3))), np.array([DirectionYaw(d)]))
    X_CH = np.eye(4)[None].copy()
    X_CH[0, :3, :3] = _RandomRotations(1, np.random.default_rng(5))
    X_CH[0, :3, :3] = CanonicalFrames(np.zeros((1, 3)), -PalmYaw(X_CH[:, :3, :3], AXIS_H))[
        0, :3, :3] @ X_CH[0, :3, :3]  # a palm-aligned hand in C
    yaw = PalmYaw((X_WC @ X_CH)[:, :3, :3], AXIS_H)[0]
    assert np.isclose(yaw, np.arctan2(d[1], d[0]))
    with pytest.raises(ValueError, match="vertical"):
        DirectionYaw([0.0, 0.0, 1.0])


def test_pose_vectors_round_trip():
    rng = np.random.default_rng(6)
    q = rng.normal(size=(10, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    pose = np.concatenate([rng.normal(size=(10, 3)), q], 1)
    assert np.allclose(PoseVectors(PoseMatrices(pose)), pose, atol=1e-12)
