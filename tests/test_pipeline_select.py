"""Choosing the executed pre-grasp by arm trials, learned lifting controllers on the arm, and
the proposal cache of the end-to-end evaluation."""

import dataclasses
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from mgdrake.evaluation.end_to_end import (
    EndToEndConfig,
    SceneScenario,
    SceneTask,
    _CachePath,
)
from mgdrake.grasp.pregrasp import LoadPreGrasps, SavePreGrasps
from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.lifting.perturbation import Perturbation
from mgdrake.lifting.policy import LiftPolicy, PolicyConfig, SavePolicyCheckpoint
from mgdrake.pipeline import lift_controllers, select
from mgdrake.pipeline import run as run_module
from mgdrake.pipeline.lift_controllers import LiftControllerError, ResolveLiftController
from mgdrake.pipeline.propose import NoPreGraspError
from mgdrake.pipeline.reach import PlanFirstReachable
from mgdrake.pipeline.run import (
    CachedProposer,
    LoadPipelineScenario,
    RunPipeline,
    SelectionRequest,
)
from mgdrake.pipeline.select import PlanByArmTrial, ProposalClock, ProposeAndChoose
from mgdrake.pipeline.simulate import SimulateReachAndLift
from mgdrake.robot import HAND_INSTANCE, PALM_LINK
from mgdrake.scene import SampleTabletopScene

FIXTURE = Path(__file__).with_name("data") / "pregrasps_small.yaml"
OPENING = SelectionRequest().finger_opening  # the pipeline's default
SHORT = LiftControllerConfig(lift_s=0.4, hold_s=0.1, lift_height_m=0.1)


@pytest.fixture(scope="module")
def pairs():
    return [p for p in LoadPreGrasps(FIXTURE) if len(p.scene.objects) == 2]


@pytest.fixture(scope="module")
def reach(pairs):
    return PlanFirstReachable(pairs, finger_opening=OPENING, progress=lambda line: None)


@pytest.fixture(scope="module")
def model_based(reach):
    """The model-based controller's unperturbed arm trial of ``reach``, without cameras.

    Measured (deterministic): it drops the cube (which stays at the table) and raises the
    cylinder 9.7 cm, so it does not succeed; the tests below check that the selection records
    and acts on exactly this outcome.
    """
    return SimulateReachAndLift(reach, controller=SHORT, cameras=False)


def _ZeroResidual(tmp_path: Path) -> Path:
    policy = LiftPolicy(PolicyConfig(hidden_sizes=[16], residual=True))
    with torch.no_grad():
        policy.actor[-1].weight.zero_()  # the mean action is exactly 0
    SavePolicyCheckpoint(tmp_path / "residual", policy=policy)
    return tmp_path / "residual"


def test_a_zero_residual_policy_on_the_arm_lifts_as_its_reference(reach, model_based,
                                                                  tmp_path):
    # The policy starts after the reach and maps its (zero) base rates through the arm's
    # differential IK: it must reproduce the model-based controller's lift.
    lifter = ResolveLiftController("teacher", num_objects=2, cameras=False,
                                   checkpoint=_ZeroResidual(tmp_path))
    assert lifter.name == "teacher" and lifter.policy is not None
    residual = SimulateReachAndLift(reach, controller=SHORT, cameras=False,
                                    policy=lifter.policy)
    assert residual.reach_end_s == model_based.reach_end_s
    np.testing.assert_allclose(residual.object_heights_m, model_based.object_heights_m,
                               atol=0.01)
    assert residual.success == model_based.success


def test_arm_trials_record_their_outcome_and_an_empty_round_is_followed_by_another(
        pairs, reach, model_based):
    lines, rounds = [], []

    def Propose(round_):
        rounds.append(round_)
        if round_ == 0:
            raise NoPreGraspError("nothing in round 0")
        return pairs, {"sample": 1.5, "optimize": 0.5}

    clock = ProposalClock(Propose)
    chosen = ProposeAndChoose(clock, rounds=3, controller=SHORT, max_trials=1,
                              finger_opening=OPENING, progress=lines.append)
    # One trial: the first reachable candidate of round 1, simulated for its metrics.
    assert chosen.pregrasp.X_WH.IsExactlyEqualTo(reach.pregrasp.X_WH)
    # The recorded trial is that reach's simulation, which drops an object: so every round
    # is proposed (a lifting trial ends them: test_a_lifting_trial_ends_the_rounds).
    assert not model_based.success
    assert chosen.pregrasp.metrics["arm_trial_success"] == 0.0
    assert chosen.pregrasp.metrics["arm_trial_min_m"] == min(model_based.object_heights_m)
    assert f"arm trial 1: candidate {reach.attempts} drops an object" in "\n".join(lines)
    assert rounds == [0, 1, 2]
    # The clock counts every round asked for, and the time of those that proposed.
    assert clock.rounds == len(rounds) and len(clock.candidates) == len(pairs) * (len(rounds) - 1)
    assert clock.sample_s == 1.5 * (len(rounds) - 1) and clock.wall_s > 0
    with pytest.raises(NoPreGraspError, match="round 0"):
        ProposeAndChoose(ProposalClock(lambda r: Propose(0)), rounds=2, controller=SHORT,
                         max_trials=3, finger_opening=OPENING)


def test_a_candidate_that_drops_an_object_unperturbed_is_not_perturbed_further(pairs,
                                                                               model_based):
    lines = []
    chosen = PlanByArmTrial(pairs, controller=SHORT, finger_opening=OPENING,
                            max_trials=1, robust_trials=1,
                            progress=lines.append)
    m = chosen.pregrasp.metrics
    assert not model_based.success and m["arm_trial_success"] == 0.0
    assert "perturbed" not in "\n".join(lines) and m["arm_trial_rate"] == 0.0
    # A lifting candidate's perturbed trials: test_the_most_robust_candidate_is_chosen_...


def test_the_most_robust_candidate_is_chosen_and_one_that_always_lifts_ends_the_search(
        pairs, monkeypatch):
    # Selection logic only: candidate k's simulations lift in the trials listed for it.
    plans = {0: [True, False, False], 1: [True, True, False], 2: [True, True, True],
             3: [True, True, True]}
    simulated = []

    def Candidates(pregrasps, **kwargs):
        for k, p in enumerate(pregrasps):
            yield SimpleNamespace(pregrasp=dataclasses.replace(p, metrics={}), attempts=k,
                                  plan_time_s=0.0)

    def Simulate(reach, perturbation=None, **kwargs):
        simulated.append((reach.attempts, perturbation is not None))
        lifted = plans[reach.attempts][sum(k == reach.attempts for k, _ in simulated) - 1]
        return SimpleNamespace(success=lifted, object_heights_m=[0.1 * lifted, 0.15],
                               max_object_displacement_mm=0.0)

    monkeypatch.setattr(select, "ReachableCandidates", Candidates)
    monkeypatch.setattr(select, "SimulateReachAndLift", Simulate)
    four, lines = [pairs[0]] * 4, []
    chosen = PlanByArmTrial(four, controller=SHORT, finger_opening=OPENING,
                            max_trials=4, robust_trials=2, progress=lines.append)
    assert chosen.attempts == 2 and chosen.pregrasp.metrics["arm_trial_rate"] == 1.0
    assert [line for line in lines if "perturbed" in line] == [
        f"arm trial {k}: {lifted} of 2 perturbed trials lift every object"
        for k, lifted in ((1, 0), (2, 1), (3, 2))]
    assert [k for k, _ in simulated] == [0] * 3 + [1] * 3 + [2] * 3  # 3 is never tried
    assert [perturbed for _, perturbed in simulated[:3]] == [False, True, True]
    simulated.clear()
    chosen = PlanByArmTrial(four, controller=SHORT, finger_opening=OPENING,
                            max_trials=2, robust_trials=2,
                            progress=lambda line: None)
    assert chosen.attempts == 1 and chosen.pregrasp.metrics["arm_trial_rate"] == 2 / 3


def test_a_lifting_trial_ends_the_rounds(pairs, monkeypatch):
    # Selection logic only: every reachable candidate's simulation lifts.
    monkeypatch.setattr(select, "ReachableCandidates", lambda pregrasps, **kwargs: iter(
        [SimpleNamespace(pregrasp=dataclasses.replace(pregrasps[0], metrics={}),
                         attempts=0, plan_time_s=0.0)]))
    monkeypatch.setattr(select, "SimulateReachAndLift", lambda reach, **kwargs: SimpleNamespace(
        success=True, object_heights_m=[0.12, 0.15], max_object_displacement_mm=0.0))
    rounds = []
    chosen = ProposeAndChoose(lambda round_: rounds.append(round_) or pairs, rounds=3,
                              controller=SHORT, max_trials=1, finger_opening=OPENING,
                              progress=lambda line: None)
    assert rounds == [0] and chosen.pregrasp.metrics["arm_trial_success"] == 1.0


def test_arm_trials_of_a_vision_student_render_its_cameras(pairs, model_based, tmp_path):
    student = LiftPolicy(PolicyConfig(variant="student", hidden_sizes=[8], residual=True))
    with torch.no_grad():
        student.actor[-1].weight.zero_()
    SavePolicyCheckpoint(tmp_path / "student", policy=student)
    lifter = ResolveLiftController("policy", num_objects=2, cameras=True,
                                   checkpoint=tmp_path / "student")
    chosen = PlanByArmTrial(pairs, controller=SHORT, finger_opening=OPENING,
                            max_trials=1, policy=lifter.policy,
                            progress=lambda line: None)
    # The zero residual lifts as its reference, the model-based controller, while the
    # cameras render for the student's point cloud.
    assert chosen.trial_cameras and chosen.trial_outcome.success == model_based.success
    np.testing.assert_allclose(chosen.trial_outcome.object_heights_m,
                               model_based.object_heights_m, atol=0.01)


def test_learned_controllers_fall_back_or_fail_clearly(tmp_path, monkeypatch):
    warnings = []
    assert ResolveLiftController("squeeze", num_objects=2, cameras=False).policy is None
    monkeypatch.setitem(lift_controllers.LEARNED_CHECKPOINTS, "policy", tmp_path / "no_student")
    fallback = ResolveLiftController("policy", num_objects=2, cameras=True,
                                     warn=warnings.append)
    assert fallback.name == "model_based" and fallback.policy is None
    assert "no 'policy' checkpoint" in warnings[-1] and "distill_policy" in warnings[-1]
    teacher = ResolveLiftController("teacher", num_objects=3, cameras=False,
                                    warn=warnings.append)
    assert teacher.name == "model_based" and "trained for 2 objects" in warnings[-1]
    with pytest.raises(LiftControllerError, match="unknown lifting controller"):
        ResolveLiftController("pid", num_objects=2, cameras=False)
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "config.yaml").write_text("variant: teacher\n")
    (tmp_path / "broken" / "policy.safetensors").write_bytes(b"not a tensor file")
    with pytest.raises(LiftControllerError, match="'teacher' controller"):
        ResolveLiftController("teacher", num_objects=2, cameras=False,
                              checkpoint=tmp_path / "broken")
    with pytest.raises(LiftControllerError):  # a named checkpoint that is missing
        ResolveLiftController("teacher", num_objects=2, cameras=False,
                              checkpoint=tmp_path / "missing")
    student = LiftPolicy(PolicyConfig(variant="student", hidden_sizes=[8]))
    SavePolicyCheckpoint(tmp_path / "student", policy=student)
    with pytest.raises(LiftControllerError, match="point cloud|--cameras"):
        ResolveLiftController("policy", num_objects=2, cameras=False,
                              checkpoint=tmp_path / "student")


def test_the_proposal_cache_is_reused_and_keyed_by_the_proposal_settings(pairs, tmp_path):
    def Config(steps: int) -> EndToEndConfig:
        return EndToEndConfig(pregrasp_cache=str(tmp_path), pipeline=LoadPipelineScenario(
            "EndToEnd", text=f"{{proposal: {{steps: {steps}, refine_steps: 2}}}}"))

    objects = [o.name for o in pairs[0].scene.objects]
    task = SceneTask(setting="Syn-Pl", index=0, objects=objects, scene_seed=5, config=Config(10))
    scenario = SceneScenario(task)
    path = _CachePath(task, scenario)
    SavePreGrasps(path, pairs[:2])
    path.with_suffix(".json").write_text(json.dumps({"sample": 12.0, "optimize": 3.0}))

    def NeverCalled(round_):
        raise AssertionError("the cached proposals must be used")

    candidates, info = CachedProposer(NeverCalled, cache=lambda round_: path,
                                      scene=pairs[0].scene, progress=lambda line: None)(0)
    assert info["sample"] == 12.0 and len(candidates) == 2
    assert candidates[0].X_WH.IsExactlyEqualTo(pairs[0].X_WH)
    # Proposals saved for another placement of the objects are proposed again, and replaced.
    moved = SampleTabletopScene(objects, seed=6)
    assert moved.to_yaml() != pairs[0].scene.to_yaml()
    fresh, fresh_info = CachedProposer(lambda round_: (pairs[2:3], {"sample": 1.0}),
                                       cache=lambda round_: path, scene=moved,
                                       progress=lambda line: None)(0)
    assert len(fresh) == 1 and fresh_info["sample"] == 1.0
    assert len(LoadPreGrasps(path)) == 1
    assert json.loads(path.with_suffix(".json").read_text())["commit"]  # provenance
    other = SceneTask(setting="Syn-Pl", index=0, objects=objects, scene_seed=5,
                      config=Config(20))
    assert _CachePath(other, SceneScenario(other)) != path


def test_the_execution_reuses_the_unperturbed_arm_trial(monkeypatch):
    """The chosen candidate's arm trial is the execution's simulation (same reach, controller
    and cameras, deterministic): the pipeline does not simulate it twice; perturbed trials
    are simulated."""
    scenario = LoadPipelineScenario("Default", text=f"""{{
        proposal: {{pregrasps: {FIXTURE}}}, selection: {{arm_trials: 1}},
        lift: {{cameras: false, object_poses: privileged}}}}""")
    calls = []
    real = run_module.SimulateReachAndLift

    def Counted(*args, **kwargs):
        calls.append(kwargs.get("perturbation"))
        return real(*args, **kwargs)

    monkeypatch.setattr(run_module, "SimulateReachAndLift", Counted)
    moved = Perturbation.Identity(1)
    report = RunPipeline(scenario, perturbations=[None, moved], progress=lambda line: None)
    assert report.stage == "done", report.error
    assert calls == [moved]  # only the perturbed trial; the arm trial was the first
    trial = report.executed.trial_outcome
    assert report.outcome is trial and report.trials[0].success == trial.success
    assert report.executed.pregrasp.metrics["arm_trial_success"] == float(trial.success)


@pytest.mark.parametrize("arm_trials", [0, 1])
def test_the_scenarios_reach_settings_plan_the_reach(arm_trials):
    """``selection.reach`` reaches the planner, with arm trials and without: the approach pose
    backs off the scenario's 8 cm along the back of the hand, not the default 6 cm."""
    scenario = LoadPipelineScenario("Default", text=f"""{{
        proposal: {{pregrasps: {FIXTURE}}},
        selection: {{arm_trials: {arm_trials}, reach: {{approach_offset: 0.08}}}},
        lift: {{cameras: false, object_poses: privileged}}}}""")
    report = RunPipeline(scenario, perturbations=[], progress=lambda line: None)
    assert report.stage == "done", report.error
    reach = report.executed
    planning = reach.planning
    context = planning.CreateDefaultContext()
    palm = planning.GetBodyByName(PALM_LINK, planning.GetModelInstanceByName(HAND_INSTANCE))
    planning.SetPositions(context, reach.plan.q_approach)
    p_approach = planning.EvalBodyPoseInWorld(context, palm).translation()
    back_off = np.linalg.norm(p_approach - reach.pregrasp.X_WH.translation())
    assert back_off == pytest.approx(0.08, abs=2e-3)


def test_the_syn_rows_run_a_synthesising_sampler_and_the_gen_rows_diffusion():
    def Sampler(setting: str, configured: str) -> str:
        pipeline = LoadPipelineScenario(
            "EndToEnd", text=f"{{proposal: {{sampler: '{configured}'}}}}")
        task = SceneTask(setting=setting, index=0, objects=["cube", "cylinder"], scene_seed=5,
                         config=EndToEndConfig(settings=[setting], pipeline=pipeline))
        return SceneScenario(task).proposal.sampler

    assert Sampler("Syn-Pl", "dfc") == "dfc"
    assert Sampler("Syn-Pl", "diffusion+dfc") == "diffusion+dfc"  # the warm-started chains
    assert Sampler("Syn-Geo-P", "diffusion") == "dfc"  # a Syn row never runs the bare sampler
    assert Sampler("Gen-Pl", "dfc") == "diffusion"
    assert Sampler("Gen-Com", "diffusion+dfc") == "diffusion"


def test_the_report_names_the_diffusion_checkpoint_its_sampler_reads():
    """So that a report's provenance can record the checkpoint's sha256."""
    def Report(sampler: str):
        scenario = LoadPipelineScenario("Default", text=(
            f"{{scene: {{objects: [no_such_object, cube]}}, proposal: {{sampler: '{sampler}'}}}}"))
        return RunPipeline(scenario, progress=lambda line: None)

    warm = Report("diffusion+dfc")
    assert warm.stage == "scene" and Path(warm.diffusion_checkpoint).name == "diffusion"
    assert Path(warm.diffusion_checkpoint).exists()
    assert Report("dfc").diffusion_checkpoint == ""
