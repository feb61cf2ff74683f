"""Grasp metrics on cases with known answers: Q1 on spheres, PN from constructed
penetrations, Div and the contact ratio on constructed data."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch
import trimesh
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from mgdrake.grasp.metrics import (
    Q1,
    ContactRatio,
    DiversityDeg,
    GraspMetrics,
    GraspQ1,
    LinkContacts,
    ObjectsInContact,
    PaperQ1,
)
from mgdrake.grasp.penetration import (
    BatchPenetrationDepth,
    MeshDistanceField,
    PenetrationDepth,
    PN_mm,
)
from mgdrake.hand.hand_model import HandModel

RADIUS = 0.03  # m, the sphere of the Q1 cases


def _Rotation(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return RotationMatrix(RollPitchYaw(*rng.uniform(-np.pi, np.pi, 3))).matrix()


def _Ring(k: int, polar: float = np.pi / 2) -> tuple[np.ndarray, np.ndarray]:
    """k contacts evenly spaced on the circle at ``polar`` angle of the sphere; normals."""
    a = 2 * np.pi * np.arange(k) / k
    n = np.stack([np.sin(polar) * np.cos(a), np.sin(polar) * np.sin(a),
                  np.full(k, np.cos(polar))], axis=1)
    return RADIUS * n, n


# -------------------------------------------------------------------------------------- Q1
@pytest.mark.parametrize("k", [3, 4])
def test_q1_of_equator_contacts_is_positive_and_rotation_invariant(k):
    x, n = _Ring(k)
    c = np.array([0.1, -0.2, 0.3])
    base = Q1(x + c, n, c, torque_length=RADIUS)
    assert base > 0.1
    fine = Q1(x + c, n, c, torque_length=RADIUS, num_edges=16)
    for seed in range(4):
        R = _Rotation(seed)
        # The cone's roll about each normal is tied to the world axes: Q1 is invariant up to
        # the linearisation, cos(pi / edges) of the cone's radius (8 edges: 0.92, 16: 0.98).
        assert Q1(x @ R.T + c, n @ R.T, c, torque_length=RADIUS) == pytest.approx(base, rel=0.06)
        assert Q1(x @ R.T + c, n @ R.T, c, torque_length=RADIUS,
                  num_edges=16) == pytest.approx(fine, rel=0.025)


def test_q1_is_zero_without_force_closure():
    x, n = _Ring(4, polar=0.5)  # a cap of the upper hemisphere: nothing pushes up
    assert Q1(x, n, np.zeros(3), torque_length=RADIUS, friction=0.5) == 0.0
    assert Q1(x[:1], n[:1], np.zeros(3), torque_length=RADIUS, friction=2.0) == 0.0
    assert Q1(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3), torque_length=RADIUS) == 0.0
    # Frictionless contacts on the equator leave z forces unresisted.
    x, n = _Ring(6)
    assert Q1(x, n, np.zeros(3), torque_length=RADIUS, friction=0.0) == 0.0


def test_q1_grows_with_friction():
    x, n = _Ring(3)
    values = [Q1(x, n, np.zeros(3), torque_length=RADIUS, friction=mu)
              for mu in (0.2, 0.5, 0.9)]
    assert 0 < values[0] < values[1] < values[2]


def test_q1_of_two_antipodal_contacts_is_zero():
    # Point contacts on one line through the centre cannot resist torque about that line,
    # whatever the friction: the wrenches span 5 dimensions.
    x = np.array([[RADIUS, 0, 0], [-RADIUS, 0, 0]])
    for seed in range(3):
        R = _Rotation(seed)
        assert Q1(x @ R.T + 0.1, x @ R.T / RADIUS, np.full(3, 0.1), torque_length=RADIUS,
                  friction=1.0) == 0.0


def test_q1_accepts_tensors_and_grasp_q1_reports_the_minimum():
    x, n = _Ring(4)
    x3, n3 = _Ring(3)
    expected = [Q1(x, n, np.zeros(3), torque_length=RADIUS),
                Q1(x3, n3, np.zeros(3), torque_length=RADIUS)]
    assert Q1(torch.as_tensor(x), torch.as_tensor(n, dtype=torch.float64), torch.zeros(3),
              torque_length=RADIUS) == pytest.approx(expected[0], rel=1e-6)
    per_object, worst = GraspQ1([x, x3], [n, n3], [np.zeros(3), np.zeros(3)],
                                torque_length=RADIUS)
    np.testing.assert_allclose(per_object, expected)
    assert worst == min(expected)
    assert GraspQ1([x, x[:1]], [n, n[:1]], [np.zeros(3)] * 2, torque_length=RADIUS)[1] == 0.0


# -------------------------------------------------------------------------------------- PN
@pytest.fixture(scope="module")
def hand() -> HandModel:
    return HandModel()


def _CollisionFrame(hand: HandModel, R_WH, p_WH, name: str):
    """World pose X_WG (4x4) of a collision primitive at the open hand, and the primitive."""
    R_WL, p_WL = hand.LinkPoses(torch.as_tensor(R_WH)[None], torch.as_tensor(p_WH)[None],
                                hand.OpenHand())
    c = next(c for c in hand.urdf.collisions if c.name == name)
    i = hand.link_names.index(c.link)
    X_WL = np.eye(4)
    X_WL[:3, :3], X_WL[:3, 3] = R_WL[0, i].numpy(), p_WL[0, i].numpy()
    return X_WL @ c.X_LG, c


# A palm pose away from the axes, high above the table.
R_WH = _Rotation(7)
p_WH = np.array([0.1, -0.2, 0.6])
Q_OPEN = np.zeros(22)


def test_pn_of_fingertip_pressed_into_a_box(hand):
    # In the open hand the fingers lie side by side along the palm's x, 22 mm apart; a box
    # 3 mm over the index fingertip, reaching 8 mm towards the middle finger, touches
    # nothing else.
    X_WG, capsule = _CollisionFrame(hand, R_WH, p_WH, "ffdistal")
    r, length = capsule.size
    face = length / 2 + r - 0.003
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    box.apply_translation([0.042, 0.0, face + 0.05])
    box.apply_transform(X_WG)
    out = PenetrationDepth(hand, R_WH, p_WH, Q_OPEN, [box])
    assert out["objects"][0] == pytest.approx(0.003, abs=5e-5)
    assert out["table"] == 0.0
    assert PN_mm(hand, R_WH, p_WH, Q_OPEN, [box]) == pytest.approx(3.0, abs=0.05)


def test_pn_of_fingertip_pressed_into_a_sphere(hand):
    X_WG, capsule = _CollisionFrame(hand, R_WH, p_WH, "ffdistal")
    r, length = capsule.size
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.01)
    sphere.apply_translation([0.0, 0.0, length / 2 + 0.01 + r - 0.003])
    sphere.apply_transform(X_WG)
    far = trimesh.creation.icosphere(subdivisions=2, radius=0.02).apply_translation([1, 1, 1])
    out = PenetrationDepth(hand, R_WH, p_WH, Q_OPEN, [far, MeshDistanceField(sphere)])
    assert out["objects"][0] == 0.0
    assert out["objects"][1] == pytest.approx(0.003, abs=5e-5)
    assert out["max"] == out["objects"][1]


def test_pn_of_the_palm_flat_on_a_box(hand):
    # The palm plate's face 0.2 mm into a block narrower than the plate: no vertex and no
    # other link touches it, only face points, and the depth is the same all over the face.
    X_WH = np.eye(4)
    X_WH[:3, :3], X_WH[:3, 3] = R_WH, p_WH
    for depth in (0.0002, 0.003):
        block = trimesh.creation.box(bounds=[[-0.015, 0.0111 - depth, 0.0],
                                             [0.03, 0.05, 0.07]]).subdivide()
        block.apply_transform(X_WH)
        out = PenetrationDepth(hand, R_WH, p_WH, Q_OPEN, [block])
        assert out["objects"][0] == pytest.approx(depth, abs=1e-6)


def test_pn_counts_the_interior_of_a_box(hand):
    # A large sphere centred in the palm box: the box's deepest point is the sphere's centre,
    # inside the box, 11 mm from its nearest face.
    X_WG, _ = _CollisionFrame(hand, R_WH, p_WH, "palm0")
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.2)
    sphere.apply_translation(X_WG[:3, 3])
    field = MeshDistanceField(sphere)
    centre_depth = -field.SignedDistance(X_WG[:3, 3][None])[0]  # the faceted sphere's
    assert centre_depth == pytest.approx(0.2, abs=1e-4)
    out = PenetrationDepth(hand, R_WH, p_WH, Q_OPEN, [field])
    assert out["objects"][0] == pytest.approx(centre_depth, abs=1e-6)


def test_pn_matches_a_dense_search(hand):
    # The palm and fingers in a duck-sized ellipsoid: the branch and bound must find what a
    # dense sampling of every capsule axis and box volume finds, without overestimating.
    ellipsoid = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    ellipsoid.apply_scale([0.04, 0.025, 0.03])
    X_WG, _ = _CollisionFrame(hand, R_WH, p_WH, "palm0")
    X_shift = np.eye(4)
    X_shift[:3, :3] = R_WH
    X_shift[:3, 3] = X_WG[:3, 3] + R_WH @ np.array([0.005, -0.03, 0.03])
    ellipsoid.apply_transform(X_shift)
    q = hand.OpenHand().numpy()[0] + 0.3 * (hand.upper - hand.lower).numpy()
    q = np.clip(q, hand.lower.numpy(), hand.upper.numpy())
    field = MeshDistanceField(ellipsoid)
    found = PenetrationDepth(hand, R_WH, p_WH, q, [field])["objects"][0]
    R_WL, p_WL = hand.LinkPoses(torch.as_tensor(R_WH)[None], torch.as_tensor(p_WH)[None],
                                torch.as_tensor(q)[None])
    dense = 0.0
    for c in hand.urdf.collisions:
        i = hand.link_names.index(c.link)
        X_WL = np.eye(4)
        X_WL[:3, :3], X_WL[:3, 3] = R_WL[0, i].numpy(), p_WL[0, i].numpy()
        X = X_WL @ c.X_LG
        if c.kind == "capsule":
            t = np.linspace(-c.size[1] / 2, c.size[1] / 2, 2000)
            dense = max(dense, (c.size[0] - field.SignedDistance(X[:3, 3] + t[:, None] *
                                                                 X[:3, 2])).max())
        else:
            axes = [np.linspace(-s / 2, s / 2, int(s / 0.001) + 1) for s in c.size]
            u = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
            dense = max(dense, (-field.SignedDistance(X[:3, 3] + u @ X[:3, :3].T)).max())
    assert dense > 0.005
    assert dense - 1e-6 <= found <= dense + 0.5e-3


def test_table_depth_is_analytic(hand):
    # Fingers straight down: the lowest point is the middle fingertip's pole, a point of the
    # surface sampling, so the expected depth is independent of the metric's formula.
    down = RotationMatrix.MakeXRotation(np.pi).matrix()
    lowest = (hand.SurfacePoints(torch.as_tensor(down)[None], torch.zeros(1, 3),
                                 hand.OpenHand())[0, :, 2]).min().item()
    p = np.array([0.0, 0.0, -lowest - 0.002])
    out = PenetrationDepth(hand, down, p, Q_OPEN, [])
    assert out["table"] == pytest.approx(0.002, abs=1e-6)
    assert out["objects"].shape == (0,) and out["max"] == out["table"]
    assert PenetrationDepth(hand, down, p, Q_OPEN, [], table_z=-0.01)["table"] == 0.0

    # Palm face down (palm y to world -z), its plate 2 mm into the table: the palm box's
    # depth is 2 mm (half thickness 11.1 mm), the wrist capsule (radius 15 mm, axis along
    # the palm's y from -10 to 10 mm) reaches 25 mm below the palm origin.
    face_down = RotationMatrix.MakeXRotation(-np.pi / 2).matrix()
    out = PenetrationDepth(hand, face_down, np.array([0.0, 0.0, 0.0111 - 0.002]), Q_OPEN, [])
    by_name = dict(zip(out["primitive_names"], out["table_per_primitive"]))
    assert by_name["palm0"] == pytest.approx(0.002, abs=1e-6)
    assert by_name["wrist"] == pytest.approx(0.025 - 0.0091, abs=1e-6)
    assert out["table"] == pytest.approx(max(by_name.values()))

    # Any pose: a box's depth is its lowest vertex's, checked against trimesh's vertices.
    X_WG, box = _CollisionFrame(hand, R_WH, p_WH, "palm1")
    vertices = trimesh.creation.box(extents=box.size, transform=X_WG).vertices
    z = vertices[:, 2].min() + 0.004
    out = PenetrationDepth(hand, R_WH, p_WH - [0, 0, z], Q_OPEN, [])
    assert dict(zip(out["primitive_names"], out["table_per_primitive"]))["palm1"] == \
        pytest.approx(0.004, abs=1e-6)


def test_pn_is_zero_far_away_and_batches(hand):
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.03)
    ball.apply_translation([0.0, 0.0, 0.03])
    out = PenetrationDepth(hand, R_WH, p_WH, Q_OPEN, [ball])
    assert out["max"] == 0.0 and out["objects"][0] == 0.0
    # A batch of two: far away, and the fingertip case above.
    X_WG, capsule = _CollisionFrame(hand, R_WH, p_WH, "ffdistal")
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.01)
    sphere.apply_translation([0.0, 0.0, capsule.size[1] / 2 + 0.01 + capsule.size[0] - 0.003])
    sphere.apply_transform(X_WG)
    batch = BatchPenetrationDepth(hand, np.stack([R_WH, R_WH]),
                                  np.stack([p_WH + [0, 0, 0.3], p_WH]),
                                  np.zeros((2, 22)), [sphere])
    np.testing.assert_allclose(batch["objects"][:, 0], [0.0, 0.003], atol=5e-5)
    np.testing.assert_allclose(batch["max"], batch["objects"][:, 0])


# ------------------------------------------------------------------------- Div and contacts
def test_diversity_in_degrees():
    q = np.tile(np.linspace(-0.3, 0.3, 22), (10, 1))
    assert DiversityDeg(q) == 0.0
    q2 = np.zeros((2, 22))
    q2[1, 5] = 0.2  # one joint at 0 and 0.2 rad: std 0.1 rad
    assert DiversityDeg(q2) == pytest.approx(np.degrees(0.1) / 22)
    spread = np.random.default_rng(0).normal(0, 0.2, (50, 22))
    assert DiversityDeg(torch.as_tensor(spread)) == pytest.approx(
        np.mean(np.degrees(np.std(spread, axis=0))))
    assert DiversityDeg(spread[:1]) == 0.0


def test_contact_ratio():
    d = np.array([
        [[0.0, 0.001, -0.0015, 0.01], [0.0021, -0.003, 0.0, np.nan]],  # 4 of 7 valid touch
        [[0.0] * 4, [0.0] * 4],
    ])
    np.testing.assert_allclose(ContactRatio(d), [4 / 7, 1.0])
    np.testing.assert_allclose(ContactRatio(d, per_object=True), [[0.75, 1 / 3], [1.0, 1.0]])
    np.testing.assert_allclose(ContactRatio(d, threshold=0.0035), [6 / 7, 1.0])
    ragged = [[np.array([0.0, 0.01]), np.array([0.001])], np.array([0.02]), np.zeros(0)]
    np.testing.assert_allclose(ContactRatio(ragged), [2 / 3, 0.0, 0.0])
    np.testing.assert_allclose(ObjectsInContact(d), [1.0, 1.0])
    np.testing.assert_allclose(ObjectsInContact(d, min_contacts=2), [0.5, 1.0])


# ------------------------------------------------------------------------- the paper's Q1
def test_link_contacts_find_the_fingertip_nearest_a_sphere(hand):
    # A 1 cm sphere 4 mm beyond the index fingertip, on its axis: the middle fingertip, 22
    # mm to the side, is 13 mm away, every other link farther.
    X_WG, capsule = _CollisionFrame(hand, R_WH, p_WH, "ffdistal")
    r, length = capsule.size
    axis_W = X_WG[:3, 2]
    centre_W = X_WG[:3, :3] @ [0.0, 0.0, length / 2 + r + 0.004 + 0.01] + X_WG[:3, 3]
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.01)
    field = MeshDistanceField(sphere.apply_translation(centre_W))
    [(x, n, links)] = LinkContacts(hand, R_WH[None], p_WH[None], Q_OPEN[None], field,
                                   threshold=0.006)
    assert links == ["ffdistal"]
    np.testing.assert_allclose(x[0], centre_W - 0.01 * axis_W, atol=1e-4)
    np.testing.assert_allclose(n[0], -axis_W, atol=1e-2)  # faceted: central differences
    [(x, _, links)] = LinkContacts(hand, R_WH[None], p_WH[None], Q_OPEN[None], field,
                                   threshold=0.0035)
    assert links == [] and x.shape == (0, 3)
    # One contact cannot close: the paper's Q1 is 0 however generous its constants.
    worst, per_object = PaperQ1(hand, R_WH[None], p_WH[None], Q_OPEN[None], [field],
                                [centre_W])
    assert worst[0] == 0.0 and per_object.shape == (1, 1)


def test_paper_q1_uses_the_links_not_the_assigned_contacts(hand):
    # The grasp of the constructed test below, with the hand placed so that every finger
    # link lies within 1 cm of a ball: the paper's Q1 is the Q1 of those links' contacts
    # with friction 1 and torque length 0.1 m, capped at 1.
    X_WG, capsule = _CollisionFrame(hand, R_WH, p_WH, "mfmiddle")
    ball = trimesh.creation.icosphere(subdivisions=4, radius=0.02)
    centre_W = X_WG[:3, :3] @ [0.0, -0.03, 0.0] + X_WG[:3, 3]
    field = MeshDistanceField(ball.apply_translation(centre_W))
    [(x, n, links)] = LinkContacts(hand, R_WH[None], p_WH[None], Q_OPEN[None], field)
    assert len(links) >= 2
    expected = min(1.0, Q1(x, n, centre_W, torque_length=0.1, friction=1.0))
    worst, _ = PaperQ1(hand, R_WH[None], p_WH[None], Q_OPEN[None], [field], [centre_W])
    assert worst[0] == pytest.approx(expected)


# ------------------------------------------------------------------------------ together
def test_grasp_metrics_of_a_constructed_grasp(hand):
    ball = trimesh.creation.icosphere(subdivisions=4, radius=RADIUS)
    spec = SimpleNamespace(name="ball", LoadMesh=ball.copy, extent=2 * RADIUS, friction=0.9)
    X_WO = RigidTransform([0.3, 0.0, RADIUS])
    x, n = _Ring(4)
    points = np.concatenate([x, [[0.0, 0.0, 2 * RADIUS]]]) + X_WO.translation()  # 1 is off
    # The hand far above: PN 0, and the contact points are given, not the hand's.
    out = GraspMetrics(hand, R_WH[None], (p_WH + [0, 0, 1])[None], Q_OPEN[None],
                       points[None, None], [spec], [X_WO])
    assert out["contact_ratio"][0] == pytest.approx(0.8)
    assert out["PN_mm"][0] == 0.0
    expected = Q1(x + X_WO.translation(), n, X_WO.translation(), torque_length=RADIUS)
    # The points are projected onto the faceted sphere and take its distance gradient.
    assert out["Q1"][0] == pytest.approx(expected, rel=0.01)
    assert out["Q1_per_object"].shape == (1, 1)
    # The paper's Q1 takes the hand's links, all far above: no contact, 0.
    assert out["Q1_paper"][0] == 0.0 and out["Q1_paper_per_object"].shape == (1, 1)
    # So does Liu et al.'s, with every contact candidate out of range.
    assert out["Q1_ddg"][0] == 0.0 and out["Q1_ddg_per_object"].shape == (1, 1)
    given = GraspMetrics(hand, R_WH[None], (p_WH + [0, 0, 1])[None], Q_OPEN[None],
                         [points[None]], [spec], [X_WO.GetAsMatrix4()],
                         contact_normals_W=[np.concatenate([n, [[0, 0, 1.0]]])[None]],
                         friction=None)
    assert given["Q1"][0] == pytest.approx(
        Q1(x + X_WO.translation(), n, X_WO.translation(), torque_length=RADIUS,
           friction=0.9), rel=1e-3)
