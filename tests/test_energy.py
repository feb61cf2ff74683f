"""Grasp energies: analytic force-closure cases and gradients against finite differences."""

import numpy as np
import pytest
import torch
from pydrake.all import RigidTransform, RollPitchYaw

from mgdrake.grasp.energy import (
    EnergyWeights,
    ForceClosureEnergy,
    GraspEnergy,
    GraspObjects,
)
from mgdrake.hand.hand_model import HandModel
from mgdrake.hand.rotation import MatrixFromRot6d, Rot6dFromMatrix
from mgdrake.objects import GetObjectSpec


def _equator(n: int, radius: float = 0.03) -> tuple[torch.Tensor, torch.Tensor]:
    a = torch.arange(n, dtype=torch.float64) * 2 * np.pi / n
    normals = torch.stack([torch.cos(a), torch.sin(a), torch.zeros_like(a)], -1)
    return (radius * normals)[None], normals[None]


@pytest.mark.parametrize("n", [3, 4, 5])
def test_symmetric_contacts_on_a_sphere_have_zero_force_closure_error(n):
    x, normals = _equator(n)
    com = torch.zeros(3, dtype=torch.float64)
    assert ForceClosureEnergy(x, normals, com, 0.1).item() == pytest.approx(0.0, abs=1e-24)
    # Shifting the object does not change it (torques are about the centre of mass).
    offset = torch.tensor([0.3, -0.2, 0.1], dtype=torch.float64)
    assert ForceClosureEnergy(x + offset, normals, com + offset, 0.1).item() == pytest.approx(
        0.0, abs=1e-24)


def test_one_sided_contacts_have_a_net_force():
    x, normals = _equator(3)
    x, normals = x[:, :2], normals[:, :2]  # two contacts 120 degrees apart: unbalanced
    assert ForceClosureEnergy(x, normals, torch.zeros(3, dtype=torch.float64), 0.1).item() == \
        pytest.approx(1.0)


@pytest.fixture(scope="module")
def setup():
    hand = HandModel(dtype=torch.float64)
    specs = [GetObjectSpec("cube"), GetObjectSpec("duck")]
    X_WO = [RigidTransform([0.0, -0.03, 0.02]), RigidTransform(RollPitchYaw(0, 0, 0.5),
                                                               [0.0, 0.04, 0.03])]
    return hand, GraspObjects(specs, X_WO, dtype=torch.float64)


def _HandsOverObjects(hand, B: int, generator, *, spread: float, joints: float):
    """Palm-down hands over the objects, low enough to touch and penetrate them a little."""
    R = torch.tensor(RollPitchYaw(np.radians([90, 0, 90])).ToRotationMatrix().matrix())
    r6 = Rot6dFromMatrix(R.expand(B, 3, 3)) + 5 * spread * torch.randn(
        B, 6, generator=generator, dtype=torch.float64)
    p = torch.tensor([-0.07, 0.0, 0.06], dtype=torch.float64) + spread * torch.randn(
        B, 3, generator=generator, dtype=torch.float64)
    q18 = joints * torch.rand(B, 18, generator=generator, dtype=torch.float64)
    contacts = torch.randint(0, len(hand.contact_candidates_L), (B, 2, 3), generator=generator)
    return p, r6, q18, contacts


def test_energy_gradient_matches_finite_differences(setup):
    hand, objects = setup
    generator = torch.Generator().manual_seed(0)
    p, r6, q18, contacts = _HandsOverObjects(hand, 4, generator, spread=0.01, joints=0.3)

    # Frictionless: with friction the force-closure gradient is exact only at a converged
    # inner minimum (test_friction_gradient_is_the_minimums_where_converged).
    def E(p, r6, q18):
        return GraspEnergy(hand, objects, MatrixFromRot6d(r6), p, hand.ExpandActuated(q18),
                           contacts, EnergyWeights(friction=0.0))["total"]

    x = [p.clone().requires_grad_(True), r6.clone().requires_grad_(True),
         q18.clone().requires_grad_(True)]
    assert (E(*x) > 0).all()
    grads = torch.autograd.grad(E(*x).sum(), x)
    eps = 1e-7
    for i in range(3):
        direction = torch.randn(x[i].shape, generator=generator, dtype=torch.float64)
        plus = [v.detach() + (eps * direction if k == i else 0) for k, v in enumerate(x)]
        minus = [v.detach() - (eps * direction if k == i else 0) for k, v in enumerate(x)]
        numeric = (E(*plus) - E(*minus)) / (2 * eps)
        analytic = (grads[i] * direction).flatten(1).sum(1)
        torch.testing.assert_close(analytic, numeric, rtol=1e-4, atol=1e-6)


def test_terms_respond_to_the_geometry(setup):
    hand, objects = setup
    R = torch.tensor(RollPitchYaw(np.radians([90, 0, 90])).ToRotationMatrix().matrix())[None]
    contacts = torch.zeros(1, 2, 3, dtype=torch.long)
    q = hand.OpenHand()
    high = GraspEnergy(hand, objects, R, torch.tensor([[-0.07, 0, 0.3]], dtype=torch.float64),
                       q, contacts, details=True)
    low = GraspEnergy(hand, objects, R, torch.tensor([[-0.07, 0, 0.005]], dtype=torch.float64),
                      q, contacts, details=True)
    assert high["penetration"].item() == 0 and high["table"].item() == 0
    assert low["penetration"].item() > 0 and low["table"].item() > 0
    # Deepest below the table: the wrist capsule (radius 15 mm, half-length 10 mm), which
    # stands along the palm normal, 25 mm below the palm origin in a palm-down pose.
    assert low["table_max"].item() == pytest.approx(0.025 - 0.005, abs=1e-9)
    bent = hand.ClampToLimits(torch.full((1, 22), 3.0, dtype=torch.float64) + hand.upper)
    assert hand.JointLimitViolation(bent + 0.1).item() > 0


def test_friction_relaxes_force_closure_monotonically():
    generator = torch.Generator().manual_seed(3)
    x = 0.03 * torch.nn.functional.normalize(torch.randn(16, 3, 3, generator=generator,
                                                         dtype=torch.float64), dim=-1)
    n = x / 0.03
    com = torch.zeros(3, dtype=torch.float64)
    errors = [ForceClosureEnergy(x, n, com, 0.1, friction=mu) for mu in (0.0, 0.3, 0.6, 1.0)]
    # The tangential forces come from a few unrolled descent steps, not an exact QP.
    for less, more in zip(errors[1:], errors[:-1]):
        assert (less <= more + 1e-3).all()
    assert (errors[-1] < errors[0]).any()
    # Frictionless balance stays balanced with friction.
    x, n = _equator(3)
    assert ForceClosureEnergy(x, n, com, 0.1, friction=0.5).item() == pytest.approx(0, abs=1e-20)


def _ContactsOnASphere(angles: torch.Tensor, radius: float = 0.03):
    """Contacts and outward normals on a sphere at (polar, azimuth) angles (B, K, 2)."""
    polar, azimuth = angles.unbind(-1)
    n = torch.stack([torch.sin(polar) * torch.cos(azimuth),
                     torch.sin(polar) * torch.sin(azimuth), torch.cos(polar)], -1)
    return radius * n, n


def test_friction_gradient_is_the_minimums_where_converged():
    generator = torch.Generator().manual_seed(2)
    # Three contacts in one hemisphere: only friction can help balance them, and the
    # friction forces sit on their cones' rims.
    angles = torch.stack([0.3 + 1.0 * torch.rand(8, 3, generator=generator, dtype=torch.float64),
                          2 * np.pi * torch.rand(8, 3, generator=generator,
                                                 dtype=torch.float64)], -1)
    com = torch.zeros(3, dtype=torch.float64)

    def E(angles, **options):
        return ForceClosureEnergy(*_ContactsOnASphere(angles), com, 0.1, friction=0.3,
                                  **options)

    # The same value either way: the same descent steps.
    assert torch.equal(E(angles), E(angles, unrolled=False))
    # Converged (2000 steps), the envelope gradient is the minimum's: finite differences.
    a = angles.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(E(a, iterations=2000, unrolled=False).sum(), a)
    direction = torch.randn(angles.shape, generator=generator, dtype=torch.float64)
    eps = 1e-6
    numeric = (E(angles + eps * direction, iterations=2000)
               - E(angles - eps * direction, iterations=2000)) / (2 * eps)
    assert (E(angles) > 1e-3).all()
    torch.testing.assert_close((grad * direction).sum((1, 2)), numeric, rtol=1e-4, atol=1e-8)
    # At the 20 steps synthesis runs it stays close to the unrolled steps' exact gradient.
    (unrolled,) = torch.autograd.grad(E(a).sum(), a)
    (envelope,) = torch.autograd.grad(E(a, unrolled=False).sum(), a)
    assert torch.nn.functional.cosine_similarity(unrolled.flatten(1), envelope.flatten(1),
                                                 dim=1).min() > 0.99


def test_box_penetration_and_lowest_corners_are_exact(setup):
    hand, _ = setup
    R = torch.tensor(RollPitchYaw(np.radians([90, 0, 90])).ToRotationMatrix().matrix())[None]
    p = torch.tensor([[0.0, 0.0, 0.1]], dtype=torch.float64)
    R_WL, p_WL = hand.LinkPoses(R, p, hand.OpenHand())
    R_WG, p_WG = hand.boxes.Poses(R_WL, p_WL)
    palm0 = hand.boxes.names.index("palm0")
    # palm0's centre sits at (0.011, 0, 0.038) in the palm frame; its thin axis (half 11.1 mm)
    # is the palm normal, vertical here. A point 4 mm inside its top face is 4 mm deep.
    centre = p_WG[0, palm0]
    inside = (centre + torch.tensor([0, 0, 0.0111 - 0.004], dtype=torch.float64))[None]
    outside = (centre + torch.tensor([0, 0, 0.02], dtype=torch.float64))[None]
    depth = hand.boxes.Penetration(R_WG, p_WG, torch.cat([inside, outside]))
    assert depth[0, palm0, 0].item() == pytest.approx(0.004, abs=1e-12)
    assert depth[0, palm0, 1].item() == 0.0
    lowest = hand.boxes.LowestPoints(R_WG, p_WG)
    assert lowest[0, palm0].item() == pytest.approx(0.1 - 0.0111, abs=1e-12)


def test_rolled_contacts_touch_where_their_capsules_do(setup):
    """A capsule contact is its axis point moved one radius along minus the object normal:
    its distance is the capsule's gap, and the rolled point lies on the object's surface when
    that gap is zero (here checked against the exact mesh for points within 1 mm)."""
    from mgdrake.grasp.energy import RolledContacts
    from mgdrake.grasp.penetration import MeshDistanceField
    hand, objects = setup
    generator = torch.Generator().manual_seed(1)
    B = 64
    p, r6, q18, contacts = _HandsOverObjects(hand, B, generator, spread=0.02, joints=0.5)
    q = hand.ExpandActuated(q18)
    R_WL, p_WL = hand.LinkPoses(MatrixFromRot6d(r6), p, q)
    x, n, d = RolledContacts(hand, objects, R_WL, p_WL, contacts)
    centres = hand.TransformPoints(R_WL, p_WL, hand.contact_centres_L)
    c = centres.gather(1, contacts.reshape(B, 6, 1).expand(B, 6, 3)).reshape(B, 2, 3, 3)
    r = torch.as_tensor(hand.contact_centres_L.radius)[contacts]
    torch.testing.assert_close((x - c).norm(dim=-1), r)
    torch.testing.assert_close(n.norm(dim=-1), torch.ones_like(r))
    for o, spec in enumerate(objects.names):
        d_c = objects.SignedDistance(o, c[:, o])
        torch.testing.assert_close(d[:, o], d_c - r[:, o])
        # Take each hand's candidate nearest the object and move the hand to close its gap:
        # the rolled point then lies on the exact mesh surface.
        gaps = (objects.SignedDistance(o, centres) - torch.as_tensor(
            hand.contact_centres_L.radius)).abs()
        nearest = contacts.clone()
        nearest[:, o, 0] = gaps.argmin(1)
        x, n, d = RolledContacts(hand, objects, R_WL, p_WL, nearest)
        shift = -d[:, o, 0, None] * n[:, o, 0]
        R_WL2, p_WL2 = hand.LinkPoses(MatrixFromRot6d(r6), p + shift, q)
        x2, _, d2 = RolledContacts(hand, objects, R_WL2, p_WL2, nearest)
        mesh = GetObjectSpec(spec).LoadMesh().apply_transform(
            np.vstack([np.hstack([objects.R_WO[o].numpy(), objects.p_WO[o].numpy()[:, None]]),
                       [0, 0, 0, 1]]))
        near = (d[:, o, 0].abs() < 0.01).numpy()  # gaps the distance grid resolves
        exact = MeshDistanceField(mesh).ClosestPoints(x2[:, o, 0].numpy()[near])[0]
        assert near.sum() >= 5
        assert np.median(np.abs(exact)) < 0.5e-3
        assert np.median(d2[:, o, 0].abs().numpy()[near]) < 0.5e-3
