"""Torch hand kinematics: agreement with Drake, coupling, and the derived point sets."""

import numpy as np
import pytest
import torch
from pydrake.all import RigidTransform, RollPitchYaw, RotationMatrix

from mgdrake.hand.hand_model import HandModel
from mgdrake.station import SetPalmPose


@pytest.fixture(scope="module")
def hand() -> HandModel:
    return HandModel(dtype=torch.float64)


def _random_configs(hand: HandModel, n: int, seed: int):
    rng = np.random.default_rng(seed)
    q = hand.lower + (hand.upper - hand.lower) * torch.as_tensor(rng.random((n, 22)))
    R = torch.as_tensor(np.stack([RotationMatrix(RollPitchYaw(*rng.uniform(-3, 3, 3))).matrix()
                                  for _ in range(n)]))
    p = torch.as_tensor(rng.uniform(-0.5, 0.5, (n, 3)))
    return R, p, q


def test_torch_fk_matches_drake_on_every_link(hand, floating_diagram):
    _, plant = floating_diagram
    context = plant.CreateDefaultContext()
    instance = plant.GetModelInstanceByName("shadow_hand")
    R, p, q = _random_configs(hand, 100, seed=0)
    R_WL, p_WL = hand.LinkPoses(R, p, q)
    assert set(hand.link_names) == {plant.get_body(b).name() for b in plant.GetBodyIndices(instance)}
    worst = 0.0
    for b in range(len(q)):
        X_WH = RigidTransform(RotationMatrix(R[b].numpy()), p[b].numpy())
        SetPalmPose(plant, context, X_WH)
        for name, value in zip(hand.finger_joints, q[b].numpy()):
            plant.GetJointByName(name, instance).set_angle(context, value)
        for i, link in enumerate(hand.link_names):
            X = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName(link, instance))
            worst = max(worst, np.abs(X.translation() - p_WL[b, i].numpy()).max())
            # Orientation error expressed as a displacement 10 cm out along the link.
            worst = max(worst, 0.1 * np.abs(X.rotation().matrix() - R_WL[b, i].numpy()).max())
    assert worst < 1e-5


def test_coupling_sets_distal_joints_from_middle(hand):
    q18 = torch.rand(5, 18, dtype=torch.float64)
    q = hand.ExpandActuated(q18)
    torch.testing.assert_close(hand.Actuated(q), q18)
    for follower, leader, ratio, offset in hand.couplings:
        assert hand.finger_joints[follower].endswith("J0")
        assert hand.finger_joints[leader].endswith("J1")
        torch.testing.assert_close(q[:, follower], ratio * q[:, leader] + offset)
    assert len(hand.couplings) == 4 and len(hand.actuated_finger_joints) == 18


def test_joint_limit_violation_is_zero_inside_and_l1_outside(hand):
    inside = (hand.lower + hand.upper)[None] / 2
    assert hand.JointLimitViolation(inside).item() == 0.0
    outside = inside.clone()
    outside[0, 0] = hand.upper[0] + 0.25
    assert hand.JointLimitViolation(outside).item() == pytest.approx(0.25)


def test_point_sets_are_attached_and_differentiable(hand):
    R, p, q = _random_configs(hand, 4, seed=1)
    q.requires_grad_(True)
    keypoints = hand.Keypoints(R, p, q)
    contacts, normals = hand.ContactCandidates(R, p, q)
    spheres, radii = hand.CollisionSpheres(R, p, q)
    surface = hand.SurfacePoints(R, p, q)
    assert keypoints.shape == (4, 31, 3)
    assert contacts.shape == normals.shape and contacts.shape[1] == len(hand.contact_candidates_L) > 40
    torch.testing.assert_close(normals.norm(dim=-1), torch.ones(normals.shape[:2], dtype=torch.float64))
    assert spheres.shape[1] == radii.shape[0] and surface.shape[1] > 500
    (keypoints.sum() + contacts.sum() + spheres.sum()).backward()
    assert q.grad is not None and torch.isfinite(q.grad).all() and q.grad.abs().sum() > 0


def test_contact_candidates_lie_on_their_capsules(hand):
    """Each capsule candidate is one radius from its capsule's axis segment, and its rolling
    centre (point minus radius times normal) lies on that segment; palm points do not roll."""
    capsules = {c.link: c for c in hand.urdf.collisions if c.kind == "capsule"}
    points = hand.contact_candidates_L
    for link, p_L, n_L, r in zip(points.link, points.p_L, points.n_L, points.radius):
        if link not in capsules:
            assert r == 0.0
            continue
        c = capsules[link]
        assert r == pytest.approx(c.size[0])
        p_G = c.X_LG[:3, :3].T @ (p_L - c.X_LG[:3, 3])
        z = np.clip(p_G[2], -c.size[1] / 2, c.size[1] / 2)
        assert np.linalg.norm(p_G - [0, 0, z]) == pytest.approx(c.size[0], abs=1e-9)
        centre_G = c.X_LG[:3, :3].T @ (p_L - r * n_L - c.X_LG[:3, 3])
        assert np.linalg.norm(centre_G[:2]) == pytest.approx(0.0, abs=1e-9)
        assert abs(centre_G[2]) <= c.size[1] / 2 + 1e-9


def test_self_collision_spheres_are_apart_in_the_open_hand(hand):
    R = torch.eye(3, dtype=torch.float64)[None]
    p = torch.zeros(1, 3, dtype=torch.float64)
    centres, radii = hand.CollisionSpheres(R, p, hand.OpenHand())
    i, j = hand.self_collision_sphere_pairs.T
    gaps = (centres[0, i] - centres[0, j]).norm(dim=-1) - radii[i] - radii[j]
    assert len(i) > 0 and gaps.min() > 0
