"""DDPM noise schedule, forward process and sampler properties; keypoint IK accuracy."""

import pytest
import torch

from mgdrake.diffusion.config import DiffusionError, ScheduleConfig
from mgdrake.diffusion.ddpm import NoiseSchedule, Sample, TrainingTimesteps
from mgdrake.diffusion.keypoint_ik import KabschPalmPose, SolveKeypointIk
from mgdrake.hand.hand_model import HandModel
from mgdrake.hand.rotation import MatrixFromRot6d


def test_schedules_decrease_to_noise():
    cosine = NoiseSchedule(ScheduleConfig())
    ab = cosine.alpha_bars
    assert cosine.num_steps == 100
    assert torch.all(ab[1:] < ab[:-1]) and torch.all((ab > 0) & (ab < 1))
    assert ab[-1] < 1e-3  # x_T is (almost) pure noise, as sampling assumes
    assert torch.allclose(cosine.betas, 1 - ab / torch.cat([torch.ones(1), ab[:-1]]).double())
    # The reference's linear 1e-4 -> 1e-2 schedule keeps 60 % of alpha_bar at T = 100.
    linear = NoiseSchedule(ScheduleConfig(beta_schedule="linear"))
    assert abs(float(linear.alpha_bars[-1]) - 0.6025) < 1e-3
    # Respacing keeps the marginals of the kept steps.
    respaced = cosine.Respaced(25)
    assert respaced.num_steps == 25 and int(respaced.timesteps[-1]) == 99
    assert torch.allclose(respaced.alpha_bars, ab[respaced.timesteps])


def test_forward_process_matches_its_marginal():
    schedule = NoiseSchedule(ScheduleConfig())
    g = torch.Generator().manual_seed(0)
    x0 = torch.full((20000, 2), 1.5)
    for step in (0, 30, 99):
        t = torch.full((20000,), step, dtype=torch.long)
        x_t = schedule.AddNoise(x0, t, torch.randn(x0.shape, generator=g))
        ab = float(schedule.alpha_bars[step])
        assert abs(float(x_t.mean()) - 1.5 * ab ** 0.5) < 0.02
        assert abs(float(x_t.var()) - (1 - ab)) < 0.03
    t = TrainingTimesteps(9, 100, g)
    assert torch.equal(t[:4] + t[5:9], torch.full((4,), 99))  # antithetic pairs


def test_sampler_with_the_exact_noise_returns_the_data():
    """With eps_theta = the true noise of x_t given x_0, the reverse chain ends at x_0."""
    x0 = torch.tensor([[0.3, -1.2, 2.0], [1.0, 0.0, -0.5]])
    for schedule in (NoiseSchedule(ScheduleConfig(clip_x0=0.0)),
                     NoiseSchedule(ScheduleConfig(clip_x0=0.0)).Respaced(10)):
        full = NoiseSchedule(ScheduleConfig())

        def Oracle(x, t):
            ab = full.alpha_bars[t].float()[:, None]
            return (x - ab.sqrt() * x0) / (1 - ab).sqrt()

        out = Sample(Oracle, schedule, x0.shape, torch.Generator().manual_seed(1))
        assert torch.allclose(out, x0, atol=1e-4)
        # Partial denoising from x0 noised at step k - 1 ends at x0 too.
        k = schedule.num_steps // 2
        x_k = schedule.AddNoise(x0, torch.full((2,), k - 1), torch.randn(x0.shape))
        out = Sample(Oracle, schedule, x0.shape, torch.Generator().manual_seed(1),
                     start=(k, x_k))
        assert torch.allclose(out, x0, atol=1e-4)
    with pytest.raises(DiffusionError, match="start needs"):
        Sample(Oracle, schedule, x0.shape, torch.Generator(), start=(0, x0))


def test_keypoint_ik_recovers_known_configurations():
    hand = HandModel(dtype=torch.float64)
    g = torch.Generator().manual_seed(0)
    B = 24
    lower, upper = hand.Actuated(hand.lower[None])[0], hand.Actuated(hand.upper[None])[0]
    q = hand.ExpandActuated(lower + (upper - lower) * torch.rand(B, 18, generator=g,
                                                                 dtype=torch.float64))
    R = MatrixFromRot6d(torch.randn(B, 6, generator=g, dtype=torch.float64))
    p = 0.1 * torch.randn(B, 3, generator=g, dtype=torch.float64)
    keypoints = hand.Keypoints(R, p, q)
    R0, p0 = KabschPalmPose(hand, keypoints)
    assert torch.allclose(R0, R, atol=1e-9) and torch.allclose(p0, p, atol=1e-9)
    result = SolveKeypointIk(hand, keypoints)
    assert float(result.max_error.max()) < 1e-3  # every keypoint within 1 mm
    assert float(hand.JointLimitViolation(result.q).max()) == 0.0
    assert torch.equal(result.q, hand.ApplyCoupling(result.q))  # J0 = J1 exactly
    assert torch.allclose(hand.Keypoints(result.R_WH, result.p_WH, result.q), keypoints,
                          atol=1e-3)
