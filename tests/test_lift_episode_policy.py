"""The lift episode runner with the learned policy ("policy" controller) in the station."""

from pathlib import Path

import numpy as np
import pytest
import torch
from pydrake.all import Simulator

from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.lifting.controller_config import (
    SMOKE_TEST_CHECKPOINT,
    LiftControllerConfig,
)
from mgdrake.lifting.perturbation import Perturbation
from mgdrake.lifting.policy import (
    LiftPolicy,
    PolicyCheckpointError,
    PolicyConfig,
    SavePolicyCheckpoint,
)
from systems.lift_episode import (
    BuildEpisode,
    EpisodeConfigError,
    EpisodeTask,
    RunLiftEpisode,
)

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "tests" / "data" / "pregrasps_small.yaml"
torch.set_num_threads(1)


def _Task(pregrasp, checkpoint, **kwargs) -> EpisodeTask:
    return EpisodeTask(pregrasp=pregrasp, controller=LiftControllerConfig(controller="policy"),
                       perturbation=Perturbation.Identity(len(pregrasp.scene.objects)),
                       policy_checkpoint=None if checkpoint is None else str(checkpoint),
                       **kwargs)


def _Subsystems(diagram) -> list[str]:
    lifting = diagram.GetSubsystemByName("lifting_station")
    return [s.get_name() for s in diagram.GetSystems()] + [
        s.get_name() for s in lifting.GetSystems()]


def test_smoke_checkpoint_runs_a_full_floating_episode(pregrasp):
    task = _Task(pregrasp, SMOKE_TEST_CHECKPOINT)
    episode = BuildEpisode(task)
    diagram, context, duration = episode.diagram, episode.context, episode.end_s
    names = _Subsystems(diagram)
    assert "lift_policy" in names and "controller" not in names
    assert duration == pytest.approx(LiftControllerConfig().duration_s)  # 1.8 s, no override
    assert diagram.GetOutputPort("action").size() == 24
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(duration)
    assert simulator.get_context().get_time() == pytest.approx(duration)
    # The policy moved the hand: its last command is not the initial one.
    policy = diagram.GetSubsystemByName("lift_policy")
    action = diagram.GetOutputPort("action").Eval(context)
    assert np.all(np.isfinite(action))
    assert np.abs(policy.GetOutputPort("base.desired_state").Eval(
        policy.GetMyContextFromRoot(context))[6:]).max() > 0
    result = RunLiftEpisode(task)
    assert result.controller == "policy" and result.error is None
    assert len(result.lift_heights_m) == 2 and np.all(np.isfinite(result.lift_heights_m))
    assert result.min_height_m == min(result.lift_heights_m)
    assert 0 <= result.objects_lifted <= 2 and result.seconds > 0


def test_policy_config_sets_the_episode_length(pregrasp, tmp_path):
    torch.manual_seed(0)
    SavePolicyCheckpoint(tmp_path / "short", policy=LiftPolicy(
        PolicyConfig(hidden_sizes=[16], episode_s=0.1)))
    episode = BuildEpisode(_Task(pregrasp, tmp_path / "short"))
    assert episode.end_s == 0.1
    with pytest.raises(PolicyCheckpointError, match="episode_s"):
        PolicyConfig(episode_s=0.0).Validate()


def test_bad_policy_tasks_raise_clear_errors(pregrasp, tmp_path):
    with pytest.raises(EpisodeConfigError, match="needs a checkpoint directory"):
        BuildEpisode(_Task(pregrasp, None))
    with pytest.raises(EpisodeConfigError, match="config.yaml is missing") as error:
        RunLiftEpisode(_Task(pregrasp, tmp_path / "nothing"))  # raised, not a failed episode
    assert isinstance(error.value.__cause__, PolicyCheckpointError)
    SavePolicyCheckpoint(tmp_path / "student", policy=LiftPolicy(
        PolicyConfig(variant="student", hidden_sizes=[16], num_points=16)))
    with pytest.raises(EpisodeConfigError, match="--cameras"):
        BuildEpisode(_Task(pregrasp, tmp_path / "student"))
    # A teacher for two objects on a one-object pre-grasp: this episode fails, recorded.
    single = next(p for p in LoadPreGrasps(FIXTURE) if len(p.scene.objects) == 1)
    result = RunLiftEpisode(_Task(single, SMOKE_TEST_CHECKPOINT))
    assert not result.success and "2 objects" in result.error


def test_zero_residual_on_the_model_based_controller_reproduces_its_lift(pregrasp, tmp_path):
    policy = LiftPolicy(PolicyConfig(hidden_sizes=[16], residual=True))
    with torch.no_grad():
        policy.actor[-1].weight.zero_()  # the mean action is exactly 0
    SavePolicyCheckpoint(tmp_path / "residual", policy=policy)
    task = _Task(pregrasp, tmp_path / "residual")
    episode = BuildEpisode(task)
    diagram, context, duration = episode.diagram, episode.context, episode.end_s
    names = _Subsystems(diagram)
    assert "lift_policy" in names and "lift_policy.reference" in names
    system = diagram.GetSubsystemByName("lift_policy")
    assert system.HasInputPort("reference.hand.desired_state")
    assert system.HasInputPort("reference.base.desired_state")
    Simulator(diagram, context).AdvanceTo(duration)
    # In the hold the reference's base target is constant, so the policy's equals it.
    reference = diagram.GetSubsystemByName("lift_policy.reference")
    np.testing.assert_allclose(
        system.GetOutputPort("base.desired_state").Eval(system.GetMyContextFromRoot(context)),
        reference.GetOutputPort("base.desired_state").Eval(
            reference.GetMyContextFromRoot(context)), atol=1e-9)
    result = RunLiftEpisode(task)
    model_based = RunLiftEpisode(EpisodeTask(
        pregrasp=pregrasp, controller=LiftControllerConfig(controller="model_based"),
        perturbation=task.perturbation))
    assert model_based.success  # the fixture grasp lifts with the model-based controller
    assert result.success and result.error is None
    np.testing.assert_allclose(result.lift_heights_m, model_based.lift_heights_m, atol=0.01)


def test_residual_policy_says_when_its_reference_is_not_connected(pregrasp):
    from pydrake.all import DiagramBuilder

    from systems.lift_episode import EpisodeScenario
    from systems.lift_policy import LiftPolicySystem, PolicyInputError
    from systems.lifting_station import (
        LiftingStationConfig,
        LiftingStationPlant,
        MakeLiftingStation,
    )
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("lifting_station", MakeLiftingStation(LiftingStationConfig(
        station=EpisodeScenario(pregrasp, Perturbation.Identity(2), hand="floating"))))
    plant = LiftingStationPlant(station)
    system = builder.AddSystem(LiftPolicySystem(
        plant, policy=LiftPolicy(PolicyConfig(hidden_sizes=[16], residual=True)),
        pregrasp=pregrasp, q_start=plant.GetPositions(plant.CreateDefaultContext())))
    builder.Connect(station.GetOutputPort("state"), system.GetInputPort("state"))
    builder.Connect(station.GetOutputPort("contact_results"),
                    system.GetInputPort("contact_results"))
    with pytest.raises(PolicyInputError, match="reference.hand.desired_state"):
        Simulator(builder.Build()).AdvanceTo(0.01)


def test_student_policy_takes_the_station_point_cloud_with_cameras(pregrasp, tmp_path):
    SavePolicyCheckpoint(tmp_path / "student", policy=LiftPolicy(
        PolicyConfig(variant="student", hidden_sizes=[16], num_points=32)))
    episode = BuildEpisode(_Task(pregrasp, tmp_path / "student", cameras=True))
    diagram, context = episode.diagram, episode.context
    system = diagram.GetSubsystemByName("lift_policy")
    Simulator(diagram, context).AdvanceTo(0.02)  # two updates (t = 0, 0.02), no error
    cloud = system.GetInputPort("point_cloud").Eval(system.GetMyContextFromRoot(context))
    assert cloud.size() > 0  # the station's fused cloud reaches the policy
