"""The pre-grasp program: the torch-to-Drake adapter's gradients, Drake's kinematics against
the torch hand model, a penetrating start made non-penetrating with its contacts touching,
failures reported as failures, parallel candidates, the dataset pass and the app's
--optimize."""

import json
import logging
from pathlib import Path

import numpy as np
import pytest
import torch
from pydrake.all import (
    ExtractGradient,
    ExtractValue,
    InitializeAutoDiff,
    IpoptSolver,
    MathematicalProgram,
    RigidTransform,
    SolverOptions,
)

from mgdrake.dataset.program_tasks import OptimizeDataset, ProgramSummary
from mgdrake.dataset.store import GraspBatch, ReadDataset, VerifyDataset, WriteShard
from mgdrake.grasp.energy import EnergyWeights, GraspEnergy, RolledContacts
from mgdrake.grasp.penetration import MeshDistanceField
from mgdrake.grasp.pregrasp import LoadPreGrasps, PreGrasp
from mgdrake.grasp.program import (
    IPOPT_ITERATION_LIMIT_WARNING,
    OptimizePreGrasps,
    PreGraspProgram,
    ProgramConfig,
    ProgramError,
    QuietIpoptIterationLimit,
)
from mgdrake.grasp.program_plant import PointKinematics
from mgdrake.grasp.provenance import MakeProvenance
from mgdrake.grasp.torch_drake import TorchFunction

from conftest import LoadApp

# A DFC grasp of duck + cube (apps/synthesize.py, seed 0), its contacts where they touch.
START = Path(__file__).parent / "data" / "program_start.yaml"


@pytest.fixture(scope="module")
def start() -> PreGrasp:
    return LoadPreGrasps(START)[0]


@pytest.fixture(scope="module")
def program(start) -> PreGraspProgram:
    torch.set_num_threads(1)
    return PreGraspProgram(start.scene)


def _FiniteDifference(f, x, step=1e-6):
    columns = []
    for i in range(len(x)):
        e = np.zeros(len(x))
        e[i] = step
        columns.append((f(x + e) - f(x - e)) / (2 * step))
    return np.stack(columns, axis=1)


def _AutoDiffJacobian(f, x, dx_dz):
    """f's derivatives with respect to z when x carries derivatives dx_dz."""
    y = f(InitializeAutoDiff(x, dx_dz).reshape(-1))
    return ExtractValue(y).reshape(-1), ExtractGradient(y)


def test_adapter_gradient_matches_finite_differences_and_chains():
    def Function(x):
        return torch.stack([torch.sin(x[0]) * x[1] ** 2, (x * x).sum().sqrt(), x[2] ** 3])

    f = TorchFunction(Function)
    x = np.array([0.3, -1.2, 0.7])
    A = np.random.default_rng(0).normal(size=(3, 5))  # x = A z: the inner derivatives
    value, gradient = _AutoDiffJacobian(f, x, A)
    np.testing.assert_allclose(value, f(x))
    np.testing.assert_allclose(gradient, _FiniteDifference(f, x) @ A, rtol=1e-6, atol=1e-8)


def test_program_costs_and_distances_have_finite_difference_gradients(program, start):
    x0 = program.hand_plant.Positions(start.X_WH, start.q)
    index = torch.as_tensor(program.ContactIndex(start))[None]
    costs = TorchFunction(lambda poses: program.CostTerms(poses, index))

    def Costs(q):  # the program's cost: torch on Drake's link poses, by the chain rule
        return costs(program.link_poses(q))

    # The warm start's contacts touch, right on the attraction's kink at d = 0: back the
    # palm off until no contact site is within 20 um of a kink (d = 0 or d = tau).
    sites = torch.arange(len(program.hand.contact_candidates_L)).repeat(1, 2, 1)
    X = start.X_WH
    for back in np.arange(0.002, 0.004, 0.0001):
        X_back = RigidTransform(X.rotation(), X.translation() + X.rotation().matrix()[:, 1] * back)
        x1 = program.hand_plant.Positions(X_back, start.q)
        poses = torch.as_tensor(program.link_poses.Value(x1))
        d = RolledContacts(program.hand, program.objects, *program._LinkPoses(poses), sites)[2]
        if torch.minimum(d.abs(), (d - program.tau).abs()).min() > 2e-5:
            break
    identity = np.eye(len(x0))
    _, gradient = _AutoDiffJacobian(Costs, x1, identity)
    np.testing.assert_allclose(gradient, _FiniteDifference(Costs, x1), rtol=1e-4, atol=1e-6)
    # Drake's signed-distance gradients (n . J at the witness points) against finite
    # differences; penetrating pairs come from EPA, whose witness points are approximate.
    distances = program.distances.NonPenetration
    _, gradient = _AutoDiffJacobian(distances, x0, identity)
    expected = _FiniteDifference(distances, x0, 1e-7)
    assert np.abs(expected).max() > 0.1
    assert np.linalg.norm(gradient - expected) <= 0.05 * np.linalg.norm(expected)


def test_force_closure_is_the_synthesis_energy(program, start):
    """The program's force-closure term at the warm start is GraspEnergy's, and Drake's link
    poses and points agree with the torch hand model's."""
    x0 = program.hand_plant.Positions(start.X_WH, start.q)
    index = program.ContactIndex(start)
    X = start.X_WH
    R_WH, p_WH = (torch.as_tensor(X.rotation().matrix())[None],
                  torch.as_tensor(X.translation())[None])
    q = torch.as_tensor(start.q)[None]
    R_WL, p_WL = program.hand.LinkPoses(R_WH, p_WH, q)
    poses = torch.as_tensor(program.link_poses.Value(x0))
    np.testing.assert_allclose(program._LinkPoses(poses)[0].numpy(), R_WL.numpy(), atol=1e-12)
    np.testing.assert_allclose(program._LinkPoses(poses)[1].numpy(), p_WL.numpy(), atol=1e-12)
    energy = GraspEnergy(program.hand, program.objects, R_WH, p_WH, q,
                         torch.as_tensor(index)[None],
                         EnergyWeights(friction=program.config.friction))
    terms = program.CostTerms(poses, torch.as_tensor(index)[None])
    weight = program.config.force_closure_weight
    assert float(terms[0]) == pytest.approx(weight * float(energy["force_closure"][0]), rel=1e-9)
    sites = program.hand.contact_centres_L
    points = PointKinematics(program.hand_plant, [sites.link[i] for i in index.reshape(-1)],
                             sites.p_L[index.reshape(-1)]).Value(x0)
    expected = program.hand.TransformPoints(R_WL, p_WL, sites)[0, index.reshape(-1)]
    np.testing.assert_allclose(points, expected.numpy(), atol=1e-12)


def _ExactContactDistances(program, pregrasp):
    """Exact mesh distance [m] of each stored contact point to its object."""
    X = pregrasp.X_WH
    out = []
    for o, c in enumerate(pregrasp.contacts):
        field = MeshDistanceField(program.specs[o].LoadMesh().apply_transform(
            program.X_WO[o].GetAsMatrix4()))
        R_WL, p_WL = program.hand.LinkPoses(torch.as_tensor(X.rotation().matrix())[None],
                                            torch.as_tensor(X.translation())[None],
                                            torch.as_tensor(pregrasp.q)[None])
        links = [program.hand.link_names.index(l) for l in c.links]
        x_W = (R_WL[0, links] @ torch.as_tensor(c.p_L, dtype=torch.float64)[..., None])[..., 0] + p_WL[0, links]
        out.append(field.SignedDistance(x_W.numpy()))
    return np.concatenate(out)


def test_a_penetrating_start_ends_non_penetrating_with_contacts_touching(program, start):
    # Push the palm 4 mm along its normal (palm -y) into the objects.
    X = start.X_WH
    pushed = PreGrasp.from_yaml(start.to_yaml())
    pushed.palm_translation = (X.translation() + X.rotation().matrix() @ [0, -0.004, 0]).tolist()
    assert program.Measure(pushed)["PN_mm"] > 1.0
    result = program.Solve(pushed)
    assert result.success, result.message
    assert result.status == "solved" and result.solver in ("SNOPT", "SNOPT (feasibility)", "IPOPT")
    assert result.metrics_before["PN_mm"] > 1.0
    assert result.pregrasp.metrics["PN_mm"] <= 0.5
    d = _ExactContactDistances(program, result.pregrasp)
    assert np.all(np.abs(d) <= 0.001 + 1e-4), d
    q = np.asarray(result.pregrasp.q)
    for follower, leader, ratio, offset in program.hand.couplings:
        assert q[follower] == pytest.approx(ratio * q[leader] + offset, abs=1e-6)
    assert np.all(q >= program.hand.lower.numpy() - 1e-6)
    assert np.all(q <= program.hand.upper.numpy() + 1e-6)
    assert result.seconds["solve"] > 0 and result.stages


def test_a_start_with_nan_fails_without_solving(program, start):
    bad = PreGrasp.from_yaml(start.to_yaml())
    bad.q = [float("nan")] + bad.q[1:]
    result = program.Solve(bad)
    assert not result.success and result.status == "invalid_start"
    assert "not finite" in result.message and not result.stages


def test_a_start_one_metre_away_is_reported_infeasible(program, start):
    far = PreGrasp.from_yaml(start.to_yaml())
    far.palm_translation = (np.asarray(start.palm_translation) + [1.0, 0.0, 0.0]).tolist()
    config = ProgramConfig(attraction_thresholds=[0.001], snopt_major_iterations=20,
                           ipopt_max_iterations=20, measure=False)
    result = PreGraspProgram(start.scene, config=config, hand=program.hand).Solve(far)
    assert not result.success and result.status == "infeasible" and result.solver == ""
    assert any(name.startswith("contact_distance") for name in result.infeasible_constraints)
    assert "contact_distance" in result.message


def test_malformed_starts_and_config_raise_clear_errors(program, start):
    wrong = PreGrasp.from_yaml(start.to_yaml())
    wrong.contacts = wrong.contacts[:1]
    with pytest.raises(ProgramError, match="assigns contacts to 1 objects"):
        program.Solve(wrong)
    config = ProgramConfig.from_yaml("attraction_thresholds: [0.002, 0.001]\nmin_distance: 0.0")
    assert config.attraction_thresholds == [0.002, 0.001] and config.min_distance == 0.0
    with pytest.raises(ProgramError, match="invalid program config"):
        ProgramConfig.from_yaml("no_such_field: 1")


def test_parallel_candidates_come_back_in_order(start):
    bad = PreGrasp.from_yaml(start.to_yaml())
    bad.palm_translation = [float("nan")] * 3
    config = ProgramConfig(attraction_thresholds=[0.001])
    results = OptimizePreGrasps([bad, start], config=config, workers=2)
    assert [r.status for r in results] == ["invalid_start", "solved"]
    assert results[1].pregrasp.metrics["PN_mm"] <= 0.5


def _SourceDataset(directory: Path, start: PreGrasp, program: PreGraspProgram) -> None:
    """A one-shard Grasp'Em dataset holding the fixture grasp twice."""
    def Pose7(X):
        q = X.rotation().ToQuaternion()
        return [*X.translation(), q.w(), q.x(), q.y(), q.z()]

    links = [[program.hand.link_names.index(l) for l in c.links] for c in start.contacts]
    batch = GraspBatch(
        object_names=[o.name for o in start.scene.objects],
        object_scales=np.array([s.scale for s in program.specs]),
        X_WO=np.array([[Pose7(X) for X in start.object_poses]] * 2),
        X_WH=np.array([Pose7(start.X_WH)] * 2), q=np.array([start.q] * 2),
        contact_link=np.array([links] * 2), contact_p_L=np.array([[c.p_L for c in start.contacts]] * 2),
        contact_candidate=np.array([program.ContactIndex(start)] * 2),
        energies={"total": np.zeros(2)},
        metrics={k: np.full(2, start.metrics[k]) for k in ("Q1", "PN_mm", "contact_ratio")},
        provenance=MakeProvenance("dfc", 0, "fixture_s0_b0"))
    WriteShard(directory, "fixture_s0_b0", batch)


def test_optimize_dataset_writes_solved_grasps_and_resumes(tmp_path, start, program):
    _SourceDataset(tmp_path, start, program)
    config = ProgramConfig(attraction_thresholds=[0.001])
    target = OptimizeDataset(tmp_path, config=config)
    assert target == tmp_path / "optimized" and VerifyDataset(target)["tasks"] == 1
    (batch,) = ReadDataset(target)
    assert len(batch) == 2 and batch.provenance["method"] == "dfc+program"
    assert np.all(batch.metrics["PN_mm"] <= 0.5)
    np.testing.assert_allclose(batch.metrics["PN_mm_before"], start.metrics["PN_mm"], atol=1e-4)
    summary = ProgramSummary(tmp_path)
    assert summary["attempted"] == 2 and summary["solved_fraction"] == 1.0
    assert summary["PN_mm_max_after"] <= 0.5 and summary["seconds_per_grasp_median"] > 0
    # The program measures Liu et al.'s Q1; the source shard was written without it.
    assert 0.0 < summary["Q1_ddg_mean_after"] < 0.37 and summary["Q1_ddg_mean_before"] is None
    OptimizeDataset(tmp_path, config=config)  # resumes: nothing left to do
    assert ProgramSummary(tmp_path)["attempted"] == 2
    # The source dataset is untouched.
    assert VerifyDataset(tmp_path)["tasks"] == 1 and len(ReadDataset(tmp_path)[0]) == 2


def test_synthesize_app_optimize_adds_the_program_summary(tmp_path):
    app = LoadApp("synthesize")
    config = tmp_path / "program.yaml"
    config.write_text("attraction_thresholds: [0.001]\nsnopt_major_iterations: 10\n"
                      "ipopt_fallback: false\n")
    out = tmp_path / "graspem"
    assert app.main(["--objects", "duck,cube", "--num", "1", "--seed", "0", "--out", str(out),
                     "--batch-size", "8", "--steps", "20", "--refine-steps", "5",
                     "--max-batches", "1", "--optimize", "--program-config", str(config)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    for key in ("solved_fraction", "PN_mm_mean_before", "PN_mm_mean_after", "PN_mm_max_after",
                "Q1_mean_before", "Q1_mean_after", "seconds_per_grasp_median"):
        assert key in summary["program"]
    assert summary["program"]["attempted"] == summary["accepted"]
    assert "accept_rate" in summary and (out / "optimized" / "manifest.json").exists()


def test_the_ipopt_fallback_hides_only_the_iteration_limit_warning(caplog):
    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(2)
    prog.AddCost((x[0] - 3) ** 4 + (x[1] + 1) ** 2)
    options = SolverOptions()
    options.SetOption(IpoptSolver().solver_id(), "max_iter", 1)

    def Warnings():
        return [r for r in caplog.records
                if r.getMessage().startswith(IPOPT_ITERATION_LIMIT_WARNING)]

    with caplog.at_level(logging.WARNING, logger="drake"):
        IpoptSolver().Solve(prog, [0.0, 0.0], options)
        assert Warnings(), "Drake no longer warns: the filter has nothing to drop"
        caplog.clear()
        with QuietIpoptIterationLimit():
            IpoptSolver().Solve(prog, [0.0, 0.0], options)
            logging.getLogger("drake").warning("another warning")
        assert not Warnings()
        assert [r.getMessage() for r in caplog.records] == ["another warning"]
