"""Liu et al.'s generalised Q1 (Q1_ddg) on cases with known answers: contacts on a sphere,
the antipodal pinch, contacts off the surface, a hand far away, bad input."""

import copy

import numpy as np
import pytest
import trimesh

from mgdrake.errors import UnknownObjectError
from mgdrake.evaluation.pregrasp import HandArrays, MeasurePreGrasps
from mgdrake.grasp.generalized_q1 import (
    ConeSupport,
    ContactsQ1,
    GeneralizedQ1,
    GeneralizedQ1Config,
    WrenchDirections,
)
from mgdrake.grasp.penetration import MeshDistanceField
from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.hand.hand_model import HandModel

RADIUS = 0.03  # m
CENTRE = np.array([0.2, -0.1, 0.05])
# The pinch of two antipodal contacts along x, torques aside: the worst grid direction has
# force parts (1, 1, 1) / sqrt(30) (torque parts of 1), where one cone's support is
# (1 + mu sqrt(2)) / sqrt(30).
PINCH = (1 + 0.7 * np.sqrt(2)) / np.sqrt(30)


@pytest.fixture(scope="module")
def hand() -> HandModel:
    return HandModel()


@pytest.fixture(scope="module")
def cube_grasp():
    """A committed single-cube pre-grasp of ``tests/data/pregrasps_small.yaml``."""
    return LoadPreGrasps("tests/data/pregrasps_small.yaml")[0]


def _Ring(k: int) -> tuple[np.ndarray, np.ndarray]:
    """k contacts evenly spaced on the sphere's equator and their inward normals."""
    a = 2 * np.pi * np.arange(k) / k
    u = np.stack([np.cos(a), np.sin(a), np.zeros(k)], axis=1)
    return CENTRE + RADIUS * u, -u


def test_the_direction_grid_is_the_six_cube_faces_at_thirds():
    s = WrenchDirections(4)
    # 4^6 grid points less the 2^6 inside the faces (every coordinate +-1/3).
    assert s.shape == (4 ** 6 - 2 ** 6, 6)
    np.testing.assert_allclose(np.linalg.norm(s, axis=1), 1.0)
    scaled = s / np.abs(s).max(axis=1, keepdims=True)
    assert np.allclose(np.sort(np.unique(np.round(scaled, 9))), [-1, -1 / 3, 1 / 3, 1])


def test_cone_support_in_the_releases_closed_form():
    a = np.array([1.0, 1.0, 1.0, -1.0, 0.0])
    b = np.array([0.0, 0.35, 1.0, 0.5, 0.0])
    # Along the normal: 1; inside the cone: the force along the direction, |r|^2 / a;
    # outside: the cone's edge, a + mu b; behind it: the apex, 0.
    np.testing.assert_allclose(ConeSupport(a, b, friction=0.7),
                               [1.0, 1.0 + 0.35 ** 2, 1.0 + 0.7, 0.0, 0.0])
    # The two forms meet on the cone (b = mu a).
    edge = ConeSupport(np.array([1.0, 1.0]), np.array([0.7 - 1e-9, 0.7 + 1e-9]), friction=0.7)
    assert edge[0] == pytest.approx(edge[1]) == pytest.approx(1.49)


def test_enclosing_and_pinching_contacts_on_a_sphere():
    x, n = _Ring(3)
    three = ContactsQ1(x, n, np.zeros(3), CENTRE)
    # The quick check: about 0.36 for 3 equatorial contacts.
    assert three == pytest.approx(0.363, abs=0.002)
    x2, n2 = _Ring(2)
    # Nearly blind to torque: the two-finger pinch scores like the enclosing grasps; the
    # torque rows (0.01 per metre, 3 cm arms) move it by about 3e-4.
    assert ContactsQ1(x2, n2, np.zeros(2), CENTRE) == pytest.approx(PINCH, abs=1e-3)
    # Four contacts can only do better than three of them (a max over contacts).
    x4, n4 = _Ring(4)
    assert ContactsQ1(x4, n4, np.zeros(4), CENTRE) >= ContactsQ1(x4[:3], n4[:3], np.zeros(3),
                                                                 CENTRE)
    # One contact cannot resist a force pulling it off: 0.
    assert ContactsQ1(x[:1], n[:1], np.zeros(1), CENTRE) == 0.0
    # The grid is symmetric, so flipping every normal changes nothing.
    assert ContactsQ1(x, -n, np.zeros(3), CENTRE) == pytest.approx(three)


@pytest.mark.parametrize("d", [0.001, 0.002, 0.01])
def test_contacts_off_the_surface_weigh_exp_minus_60_per_metre(d):
    x, n = _Ring(3)
    on = ContactsQ1(x, n, np.zeros(3), CENTRE)
    # Moved out along their normals by d: the same cones, weighed by exp(-60 d) (1 mm: 0.94,
    # 1 cm: 0.55); the longer torque arms move it by ~1e-5.
    off = ContactsQ1(x - d * n, n, np.full(3, d), CENTRE)
    assert off == pytest.approx(np.exp(-60 * d) * on, rel=1e-3)
    # Penetration counts like separation.
    inside = ContactsQ1(x + d * n, n, np.full(3, -d), CENTRE)
    assert inside == pytest.approx(off, rel=1e-3)


def test_no_contact_within_range_is_zero_not_nan():
    x, n = _Ring(3)
    config = GeneralizedQ1Config()
    far = ContactsQ1(x, n, np.full(3, config.max_distance + 1e-3), CENTRE)
    assert far == 0.0
    assert ContactsQ1(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), CENTRE) == 0.0
    with pytest.raises(ValueError, match="one normal and one distance"):
        ContactsQ1(x, n[:2], np.zeros(3), CENTRE)
    with pytest.raises(ValueError, match="friction > 0"):
        GeneralizedQ1Config(friction=0.0).Validate()


def test_hand_candidates_measured_against_the_mesh(hand, cube_grasp):
    # A ball at the grasped cube's centre, inside the grasp: the hand's 45 candidates
    # measured on its mesh give the value of their analytic sphere contacts.
    R, p, q = HandArrays([cube_grasp])
    centre = cube_grasp.scene.objects[0].X_WO.translation()
    radius = 0.02
    ball = trimesh.creation.icosphere(subdivisions=5, radius=radius).apply_translation(centre)
    worst, per_object = GeneralizedQ1(hand, R, p, q, [MeshDistanceField(ball)], [centre])
    assert per_object.shape == (1, 1) and worst[0] == per_object[0, 0]
    x = hand.ContactCandidates(R, p, q)[0][0].double().numpy()
    u = (x - centre) / np.linalg.norm(x - centre, axis=1, keepdims=True)
    expected = ContactsQ1(centre + radius * u, -u, np.linalg.norm(x - centre, axis=1) - radius,
                          centre)
    assert expected > 0.1
    assert worst[0] == pytest.approx(expected, rel=0.01)


def test_a_hand_far_away_scores_zero(hand, cube_grasp):
    R, p, q = HandArrays([cube_grasp])
    scene = cube_grasp.scene
    fields = [MeshDistanceField(s.LoadMesh().apply_transform(o.X_WO.GetAsMatrix4()))
              for s, o in zip(scene.Specs(), scene.objects)]
    centres = [o.X_WO.translation() for o in scene.objects]
    at_grasp, _ = GeneralizedQ1(hand, R, p, q, fields, centres)
    assert 0.2 < at_grasp[0] < 0.37
    far, _ = GeneralizedQ1(hand, R, p + [0.0, 0.0, 1.0], q, fields, centres)
    assert far[0] == 0.0
    with pytest.raises(ValueError, match="one centre per object"):
        GeneralizedQ1(hand, R, p, q, fields, centres * 2)


def test_pregrasp_evaluation_reports_q1_ddg_and_names_an_unknown_object(hand, cube_grasp):
    measured = MeasurePreGrasps(hand, [cube_grasp])
    assert 0.2 < measured["Q1_ddg"][0] < 0.37
    unknown = copy.deepcopy(cube_grasp)
    unknown.scene.objects[0].name = "teapot_that_is_not_there"
    with pytest.raises(UnknownObjectError, match="teapot_that_is_not_there"):
        MeasurePreGrasps(hand, [unknown])


def test_the_limits_benchmark_changes_one_thing_at_a_time():
    """benchmarks/q1ddg_limits.py: its as-measured value is the metric's, and each variant
    only adds contacts or weight, so it can only score higher."""
    import torch
    from conftest import CUBE_AND_CYLINDER, PREGRASPS_SMALL, LoadBenchmark

    from mgdrake.evaluation.pregrasp import ContactPointsW
    from mgdrake.grasp.metrics import GraspMetrics
    from mgdrake.grasp.pregrasp import HandArrays, LoadPreGrasps

    limits = LoadBenchmark("q1ddg_limits")
    grasp = LoadPreGrasps(PREGRASPS_SMALL)[CUBE_AND_CYLINDER]
    hand = HandModel(dtype=torch.float64)
    rows = limits.ObjectRows(hand, grasp, GeneralizedQ1Config())
    measured = GraspMetrics(hand, *HandArrays([grasp]), ContactPointsW(hand, [grasp]),
                            grasp.scene.Specs(), [o.X_WO for o in grasp.scene.objects])
    assert [r["object"] for r in rows] == ["cube", "cylinder"]
    for row, expected in zip(rows, measured["Q1_ddg_per_object"][0]):
        assert row["Q1_ddg"] == pytest.approx(expected, abs=1e-9)
        assert row["near_weigh_one"] >= row["Q1_ddg"] - 1e-12
        assert row["union"] >= max(row["Q1_ddg"], row["assigned"]) - 1e-12
        assert row["binding_axis"][0] in "xyz" and -1.0 <= row["binding_towards_other"] <= 1.0
