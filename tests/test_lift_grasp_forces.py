"""The OSQP grasp-force QP: friction cones, minimum normal force and gravity balance."""

from pathlib import Path

import numpy as np
import pytest

from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.lifting.contacts import PreGraspContactGeometry
from mgdrake.lifting.grasp_forces import GraspForceError, GraspForceQp
from mgdrake.station import MakeStation, Scenario

FIXTURE = Path(__file__).parent / "data" / "pregrasps_small.yaml"


def _ConeMargin(f: np.ndarray, n: np.ndarray, mu: float) -> np.ndarray:
    f_n = np.einsum("ij,ij->i", f, n)
    f_t = np.linalg.norm(f - f_n[:, None] * n, axis=1)
    return mu * f_n - f_t


def test_pinch_of_a_box_balances_gravity_inside_the_friction_cones():
    mass, mu, f_min = 0.1, 0.5, 0.5
    qp = GraspForceQp(2, friction=mu, min_normal_force=f_min)
    n = np.array([[-1.0, 0, 0], [1.0, 0, 0]])
    solution = qp.Solve(p_WC=[[0.02, 0, 0], [-0.02, 0, 0]], n_WC=n, p_WCm=[0, 0, 0], mass=mass)
    f = solution.f_W
    assert solution.solved
    assert f.sum(axis=0) == pytest.approx([0, 0, mass * 9.81], abs=1e-3)
    # Each finger carries half the weight; the least squeeze that holds it sits on the
    # inscribed pyramid: f_n = (m g / 2) / (mu cos(pi / 8)).
    assert f[:, 2] == pytest.approx([mass * 9.81 / 2] * 2, abs=1e-3)
    expected_normal = mass * 9.81 / 2 / (mu * np.cos(np.pi / 8))
    assert np.einsum("ij,ij->i", f, n) == pytest.approx([expected_normal] * 2, rel=1e-3)
    assert np.all(_ConeMargin(f, n, mu) >= -1e-4)


def test_minimum_normal_force_and_lift_acceleration():
    qp = GraspForceQp(2, friction=1.0, min_normal_force=3.0)
    n = np.array([[-1.0, 0, 0], [1.0, 0, 0]])
    solution = qp.Solve(p_WC=[[0.02, 0, 0], [-0.02, 0, 0]], n_WC=n, p_WCm=[0, 0, 0],
                        mass=0.05, a_WCm=[0, 0, 2.0])
    assert np.einsum("ij,ij->i", solution.f_W, n).min() >= 3.0 - 1e-4
    assert solution.f_W.sum(axis=0)[2] == pytest.approx(0.05 * (9.81 + 2.0), abs=1e-3)


def test_contacts_that_cannot_hold_fall_back_to_the_best_compromise():
    # One contact pushing sideways cannot balance gravity: residual reported, still feasible.
    qp = GraspForceQp(1, friction=0.5, min_normal_force=1.0)
    solution = qp.Solve(p_WC=[[0.02, 0, 0]], n_WC=[[-1.0, 0, 0]], p_WCm=[0, 0, 0], mass=0.1)
    assert solution.wrench_residual[:3].max() > 0.1
    assert _ConeMargin(solution.f_W, np.array([[-1.0, 0, 0]]), 0.5)[0] >= -1e-4
    with pytest.raises(GraspForceError, match="unit"):
        qp.Solve(p_WC=[[0, 0, 0]], n_WC=[[2.0, 0, 0]], p_WCm=[0, 0, 0], mass=0.1)
    with pytest.raises(GraspForceError, match="at least one contact"):
        GraspForceQp(0, friction=0.5, min_normal_force=1.0)


def test_force_solution_balances_gravity_on_a_fixture_grasp():
    pregrasp = LoadPreGrasps(FIXTURE)[9]  # cube + cylinder; both balance at mu 0.6
    plant = MakeStation(Scenario(scene=pregrasp.scene)).GetSubsystemByName("plant")
    for geometry, obj in zip(PreGraspContactGeometry(plant, pregrasp), pregrasp.scene.objects):
        assert np.abs(geometry.gap).max() < 0.006  # contacts lie on (or near) the surface
        X_WO = obj.X_WO
        p_W = X_WO.multiply(geometry.p_O.T).T
        n_W = X_WO.rotation().multiply(geometry.n_O.T).T
        mass = plant.GetBodyByName(geometry.body_name).default_mass()
        solution = GraspForceQp(len(p_W), friction=0.6, min_normal_force=1.0).Solve(
            p_WC=p_W, n_WC=n_W, p_WCm=X_WO.translation(), mass=mass)
        assert solution.solved
        assert solution.f_W.sum(axis=0) == pytest.approx([0, 0, mass * 9.81], abs=2e-3)
        assert solution.wrench_residual[3:].max() < 1e-3  # torques balance too
        assert np.all(_ConeMargin(solution.f_W, n_W, 0.6) >= -1e-4)
        assert np.einsum("ij,ij->i", solution.f_W, n_W).min() >= 1.0 - 1e-4
