"""The lift episode runner with the learned policy ("policy" controller) in the station."""

from pathlib import Path

import numpy as np
import pytest
import torch
from pydrake.all import Simulator

from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.lifting.episode import (
    BuildEpisode,
    EpisodeConfigError,
    EpisodeTask,
    RunLiftEpisode,
)
from mgdrake.lifting.perturbation import Perturbation
from mgdrake.lifting.policy import (
    LiftPolicy,
    PolicyCheckpointError,
    PolicyConfig,
    SavePolicyCheckpoint,
)

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "tests" / "data" / "pregrasps_small.yaml"
SMOKE_CHECKPOINT = ROOT / "checkpoints" / "lift_policy" / "teacher"
CUBE_AND_CYLINDER = 4
torch.set_num_threads(1)


@pytest.fixture(scope="module")
def pregrasp():
    return LoadPreGrasps(FIXTURE)[CUBE_AND_CYLINDER]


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
    task = _Task(pregrasp, SMOKE_CHECKPOINT)
    diagram, context, duration = BuildEpisode(task)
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
    diagram, context, duration = BuildEpisode(_Task(pregrasp, tmp_path / "short"))
    assert duration == 0.1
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
    result = RunLiftEpisode(_Task(single, SMOKE_CHECKPOINT))
    assert not result.success and "2 objects" in result.error
