"""The optional Q1-aligned force-closure terms: Q1's wrenches, the wrench margin, and their
gradients; off by default, so the default energy is unchanged."""

import numpy as np
import torch
from test_energy import _HandsOverObjects, setup  # noqa: F401 (the fixture)

from mgdrake.grasp.energy import (
    ConeWrenches,
    EnergyWeights,
    GraspEnergy,
    MarginDirections,
    WrenchMarginEnergy,
)
from mgdrake.grasp.metrics import Q1, ContactWrenches
from mgdrake.hand.rotation import MatrixFromRot6d

RHO = 0.03  # the sphere's radius: Q1's torque length, half its extent


def _equator(angles) -> tuple[torch.Tensor, torch.Tensor]:
    a = torch.as_tensor(angles, dtype=torch.float64)
    normals = torch.stack([torch.cos(a), torch.sin(a), torch.zeros_like(a)], -1)
    return (RHO * normals)[None], normals[None]


def _Margin(angles, margin):
    x, n = _equator(angles)
    return WrenchMarginEnergy(x, n, torch.zeros(3, dtype=torch.float64), RHO,
                              margin=margin).item()


def test_cone_wrenches_are_q1s():
    generator = torch.Generator().manual_seed(1)
    n = torch.nn.functional.normalize(torch.randn(4, 3, generator=generator,
                                                  dtype=torch.float64), dim=-1)
    x, com = RHO * n + 0.01, torch.tensor([0.01, 0.0, 0.0], dtype=torch.float64)
    np.testing.assert_allclose(
        ConeWrenches(x[None], n[None], com, RHO)[0].numpy(),
        ContactWrenches(x.numpy(), n.numpy(), com.numpy(), torque_length=RHO), atol=1e-12)


def test_margin_is_zero_for_spread_contacts_and_positive_for_clustered_ones():
    spread = [0, 2 * np.pi / 3, 4 * np.pi / 3]  # Q1 = 0.276
    clustered = [0.0, 0.5, 1.0]  # all on one side: Q1 = 0
    x, n = _equator(spread)
    assert Q1(x[0].numpy(), n[0].numpy(), np.zeros(3), torque_length=RHO) > 0.25
    assert _Margin(spread, 0.25) == 0.0
    assert _Margin(clustered, 0.25) > 0.1
    # Asking for more than the grasp has costs something, and more the more one asks.
    assert 0 < _Margin(spread, 0.35) < _Margin(spread, 0.5)
    assert _Margin(clustered, 0.1) < _Margin(clustered, 0.25)


def test_margin_search_finds_the_weak_direction():
    # Contacts 100 degrees apart: Q1 = 0.19; the fixed starts alone overestimate it.
    x, n = _equator([0, 1.75, 3.5])
    q1 = Q1(x[0].numpy(), n[0].numpy(), np.zeros(3), torque_length=RHO)
    w = ConeWrenches(x, n, torch.zeros(3, dtype=torch.float64), RHO)
    starts = (MarginDirections() @ w[0].T).amax(-1).min().item()
    found = WrenchMarginEnergy(x, n, torch.zeros(3, dtype=torch.float64), RHO, margin=1.0)
    # mean (1 - h)^2 <= (1 - min h)^2: some direction's support is near Q1.
    assert starts > q1 + 0.05
    assert 1 - found.sqrt().item() < starts


def test_margin_gradient_matches_finite_differences():
    generator = torch.Generator().manual_seed(2)
    x = RHO * torch.nn.functional.normalize(
        torch.randn(3, 3, 3, generator=generator, dtype=torch.float64), dim=-1)
    n = torch.nn.functional.normalize(x + 0.01 * torch.randn(
        x.shape, generator=generator, dtype=torch.float64), dim=-1)
    com = torch.zeros(3, dtype=torch.float64)

    def E(x, n):
        # Fixed directions (no search): a piecewise-smooth function of the wrenches.
        return WrenchMarginEnergy(x, n, com, RHO, margin=0.5, search_steps=0, polish_steps=0)

    x.requires_grad_(True)
    gx = torch.autograd.grad(E(x, n).sum(), x)[0]
    direction = torch.randn(x.shape, generator=generator, dtype=torch.float64)
    eps = 1e-7
    numeric = (E(x.detach() + eps * direction, n) - E(x.detach() - eps * direction, n)) / (
        2 * eps)
    torch.testing.assert_close((gx * direction).flatten(1).sum(1), numeric, rtol=1e-5,
                               atol=1e-8)


def test_options_are_off_by_default_and_change_the_energy(setup):  # noqa: F811
    hand, objects = setup
    generator = torch.Generator().manual_seed(0)
    p, r6, q18, contacts = _HandsOverObjects(hand, 4, generator, spread=0.01, joints=0.3)
    args = (hand, objects, MatrixFromRot6d(r6), p, hand.ExpandActuated(q18), contacts)
    default = GraspEnergy(*args, EnergyWeights())
    assert "wrench_margin" not in default
    rho = GraspEnergy(*args, EnergyWeights(q1_torque_length=True))
    # Half the objects' extents (a few cm) instead of 0.1 m: torques weigh more.
    assert (rho["force_closure"] > default["force_closure"]).all()
    margin = GraspEnergy(*args, EnergyWeights(wrench_margin=10.0))
    assert (margin["wrench_margin"] > 0).all()
    torch.testing.assert_close(margin["total"],
                               default["total"] + 10.0 * margin["wrench_margin"])
