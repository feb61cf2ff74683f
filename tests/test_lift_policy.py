"""LiftPolicySystem composed into a fresh Diagram with the lifting station; checkpoints."""

import numpy as np
import pytest
import torch
from pydrake.all import DiagramBuilder, Simulator

from mgdrake.errors import MgdrakeError
from mgdrake.lifting.controller_config import SMOKE_TEST_CHECKPOINT
from mgdrake.lifting.perturbation import Perturbation
from mgdrake.lifting.policy import (
    LiftPolicy,
    LoadPolicyCheckpoint,
    PolicyCheckpointError,
    PolicyConfig,
    SavePolicyCheckpoint,
)
from systems.lift_episode import EpisodeScenario
from systems.lift_policy import LiftPolicySystem
from systems.lifting_station import (
    LiftingStationConfig,
    LiftingStationPlant,
    MakeLiftingStation,
)

torch.set_num_threads(1)


def _Policy(seed: int = 0, **kwargs) -> LiftPolicy:
    torch.manual_seed(seed)
    policy = LiftPolicy(PolicyConfig(hidden_sizes=[32, 32], **kwargs))
    with torch.no_grad():  # visible actions, so a round trip compares real numbers
        policy.actor[-1].weight.normal_(0.0, 0.05)
    return policy


def _Compose(pregrasp, policy, **system_kwargs):
    # Exactly what the README shows: the station and the policy in a fresh DiagramBuilder.
    config = LiftingStationConfig(station=EpisodeScenario(
        pregrasp, Perturbation.Identity(len(pregrasp.scene.objects)), hand="floating"))
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("lifting_station", MakeLiftingStation(config))
    plant = LiftingStationPlant(station)
    q_start = plant.GetPositions(plant.CreateDefaultContext())
    lift_policy = builder.AddNamedSystem("lift_policy", LiftPolicySystem(
        plant, policy=policy, pregrasp=pregrasp, q_start=q_start, hand_variant="floating",
        **system_kwargs))
    builder.Connect(station.GetOutputPort("state"), lift_policy.GetInputPort("state"))
    builder.Connect(station.GetOutputPort("contact_results"),
                    lift_policy.GetInputPort("contact_results"))
    builder.Connect(lift_policy.GetOutputPort("hand.desired_state"),
                    station.GetInputPort("hand.desired_state"))
    builder.Connect(lift_policy.GetOutputPort("base.desired_state"),
                    station.GetInputPort("base.desired_state"))
    diagram = builder.Build()
    return diagram, lift_policy


def _Actions(pregrasp, policy, duration: float = 0.1) -> np.ndarray:
    actions = []
    diagram, _ = _Compose(pregrasp, policy, step_hook=lambda c, o, a, lp, v: actions.append(a))
    Simulator(diagram).AdvanceTo(duration)
    return np.array(actions)


def test_policy_system_composes_runs_at_the_control_rate_without_feedthrough(pregrasp):
    calls = []
    diagram, system = _Compose(pregrasp, _Policy(), step_hook=lambda c, o, a, lp, v:
                               calls.append((c.get_time(), o["vector"].size, a, v)))
    for i in range(system.num_output_ports()):
        assert not system.HasDirectFeedthrough(i)
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.2)
    # 50 Hz over [0, 0.2]: updates at 0, 0.02, ..., 0.18; the one at 0.2 would start the
    # next step.
    assert len(calls) == 10
    times = np.array([t for t, _, _, _ in calls])
    np.testing.assert_allclose(np.diff(times), 0.02, atol=1e-9)
    assert all(n == 182 + 2 * 24 for _, n, _, _ in calls)  # Table I, teacher, two objects
    context = system.GetMyContextFromRoot(simulator.get_context())
    command = system.GetOutputPort("hand.desired_state").Eval(context)
    assert command.shape == (40,) and np.all(np.isfinite(command))
    base = system.GetOutputPort("base.desired_state").Eval(context)
    assert base.shape == (12,)
    # v_d is the twist: within the configured speeds (0.2 m/s, 0.5 rad/s), and not zero.
    assert np.all(np.abs(base[6:9]) <= 0.2) and np.all(np.abs(base[9:]) <= 0.5)
    assert np.abs(base[6:]).max() > 1e-4

def test_checkpoint_round_trip_gives_identical_actions(pregrasp, tmp_path):
    policy = _Policy(seed=3)
    before = _Actions(pregrasp, policy)
    SavePolicyCheckpoint(tmp_path / "ckpt", policy=policy)
    assert sorted(p.name for p in (tmp_path / "ckpt").iterdir()) == [
        "config.yaml", "policy.safetensors"]
    loaded = LoadPolicyCheckpoint(tmp_path / "ckpt")
    after = _Actions(pregrasp, loaded)
    assert before.shape == (5, 24) and np.abs(before).max() > 1e-3
    np.testing.assert_array_equal(before, after)


def test_sampled_actions_are_reproducible_with_a_seed(pregrasp):
    policy = _Policy()
    runs = []
    for seed in (7, 7, 8):
        actions = []
        diagram, _ = _Compose(pregrasp, policy, seed=seed,
                              step_hook=lambda c, o, a, lp, v: actions.append(a))
        Simulator(diagram).AdvanceTo(0.05)
        runs.append(np.array(actions))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert np.abs(runs[0] - runs[2]).max() > 1e-3


def test_bad_checkpoints_give_clear_errors(tmp_path):
    with pytest.raises(PolicyCheckpointError, match="config.yaml is missing"):
        LoadPolicyCheckpoint(tmp_path / "nothing")
    SavePolicyCheckpoint(tmp_path / "ok", policy=_Policy())
    corrupt = tmp_path / "ok"
    (corrupt / "policy.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(PolicyCheckpointError, match="corrupt") as error:
        LoadPolicyCheckpoint(corrupt)
    assert isinstance(error.value, MgdrakeError)
    SavePolicyCheckpoint(tmp_path / "wide", policy=_Policy())
    (tmp_path / "wide" / "config.yaml").write_text(
        PolicyConfig(hidden_sizes=[64, 64]).to_yaml())  # weights for [32, 32]
    with pytest.raises(PolicyCheckpointError, match="do not fit"):
        LoadPolicyCheckpoint(tmp_path / "wide")
    (tmp_path / "wide" / "config.yaml").write_text("variant: sideways\n")
    with pytest.raises(PolicyCheckpointError, match="unknown policy variant"):
        LoadPolicyCheckpoint(tmp_path / "wide")


def test_committed_smoke_checkpoint_loads_and_steps(pregrasp):
    policy = LoadPolicyCheckpoint(SMOKE_TEST_CHECKPOINT)
    assert policy.config.variant == "teacher" and policy.config.num_objects == 2
    actions = _Actions(pregrasp, policy, duration=0.04)
    assert actions.shape == (2, 24) and np.all(np.isfinite(actions))


def test_student_variant_takes_a_point_cloud_and_says_when_it_is_missing(pregrasp):
    from systems.lift_policy import PolicyInputError
    policy = _Policy(variant="student", num_points=32)
    assert policy.config.observation_size == 182  # Table I without the object rows
    points = np.random.default_rng(0).normal(0.0, 0.05, (32, 3))
    action, _, _ = policy.Act(np.zeros(182), points)
    moved, _, _ = policy.Act(np.zeros(182), points + [0.0, 0.0, 0.05])
    assert action.shape == (24,) and np.abs(action - moved).max() > 0  # the cloud matters
    diagram, system = _Compose(pregrasp, policy)
    assert [system.get_input_port(i).get_name() for i in range(system.num_input_ports())] == [
        "state", "contact_results", "point_cloud"]
    with pytest.raises(PolicyInputError, match="point_cloud"):
        Simulator(diagram).AdvanceTo(0.01)  # the station has no cameras here


def test_held_actions_are_chosen_every_hold_period_and_kept_in_between(pregrasp):
    policy = _Policy(action_hold_s=0.06)  # three 20 ms periods per action
    assert policy.config.hold_updates == 3
    calls = []
    diagram, system = _Compose(pregrasp, policy, seed=4, step_hook=lambda c, o, a, lp, v:
                               calls.append((c.get_time(), a)))
    simulator = Simulator(diagram)
    context = system.GetMyContextFromRoot(simulator.get_context())

    def HandCommand(t):
        simulator.AdvanceTo(t)
        return system.GetOutputPort("hand.desired_state").Eval(context).copy()

    first = HandCommand(0.001)  # after the update at 0 (an action)
    np.testing.assert_array_equal(HandCommand(0.05), first)  # 0.02, 0.04 hold it
    assert np.abs(HandCommand(0.07) - first).max() > 1e-4  # 0.06 draws a new one
    simulator.AdvanceTo(0.2)
    times = np.array([t for t, _ in calls])
    np.testing.assert_allclose(times, [0.0, 0.06, 0.12, 0.18], atol=1e-9)
    actions = np.array([a for _, a in calls])
    assert np.abs(np.diff(actions, axis=0)).min(axis=1).min() > 0  # sampled anew each time
    with pytest.raises(PolicyCheckpointError, match="action_hold_s"):
        PolicyConfig(action_hold_s=-0.1).Validate()
