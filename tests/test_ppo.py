"""PPO maths on synthetic batches, a real rollout in the floating station, train/resume."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.learning.curriculum import (
    CurriculumConfig,
    CurriculumError,
    CurriculumPhase,
    ImpreciseFraction,
)
from mgdrake.learning.ppo import (
    Gae,
    LiftReward,
    PpoConfig,
    PpoLoss,
    PpoTrainConfig,
    RewardConfig,
    RolloutConfig,
    TrainingError,
)
from mgdrake.learning.rollout import EvaluatePolicy, RolloutWorker
from mgdrake.learning.train_ppo import Train
from mgdrake.lifting.policy import (
    LiftPolicy,
    LoadPolicyCheckpoint,
    PolicyConfig,
    PolicyWeights,
)

FIXTURE = str(Path(__file__).parent / "data" / "pregrasps_small.yaml")
CUBE_AND_CYLINDER = 4
torch.set_num_threads(1)


def _TinyConfig(**kwargs) -> PpoTrainConfig:
    return PpoTrainConfig(policy=PolicyConfig(hidden_sizes=[32, 32]),
                          ppo=PpoConfig(minibatch_size=4, epochs=2),
                          rollout=RolloutConfig(pregrasps=FIXTURE, episode_s=0.1),
                          steps_per_iteration=5, num_workers=1, **kwargs)


def test_gae_matches_a_hand_computation_and_restarts_at_episode_ends():
    advantages, returns = Gae(rewards=np.array([1.0, 2.0, 3.0]),
                              values=np.array([0.5, 1.0, 2.0]),
                              next_values=np.array([1.0, 4.0, 5.0]),
                              episode_ends=np.array([False, True, True]),
                              gamma=0.9, gae_lambda=0.5)
    # deltas: 1 + 0.9 - 0.5 = 1.4, 2 + 3.6 - 1 = 4.6, 3 + 4.5 - 2 = 5.5
    np.testing.assert_allclose(advantages, [1.4 + 0.45 * 4.6, 4.6, 5.5])
    np.testing.assert_allclose(returns, advantages + [0.5, 1.0, 2.0])


def test_ppo_loss_is_the_clipped_surrogate():
    torch.manual_seed(0)
    policy = LiftPolicy(PolicyConfig(hidden_sizes=[16]))
    config = PpoConfig(clip=0.2, value_coef=0.5, entropy_coef=0.01)
    obs = torch.randn(8, policy.config.observation_size)
    with torch.no_grad():
        distribution, values = policy.Distribution(obs)
        actions = distribution.sample()
        log_probs = distribution.log_prob(actions).sum(-1)
    advantages = torch.linspace(-1.0, 1.0, 8)
    returns = torch.randn(8)
    with torch.no_grad():
        same = PpoLoss(policy, observations=obs, actions=actions, old_log_probs=log_probs,
                       advantages=advantages, returns=returns, config=config)
    assert float(same["policy_loss"]) == pytest.approx(-float(advantages.mean()), abs=1e-6)
    assert float(same["approx_kl"]) == pytest.approx(0.0, abs=1e-6)
    assert float(same["clip_fraction"]) == 0.0
    assert float(same["value_loss"]) == pytest.approx(float(((values - returns) ** 2).mean()),
                                                      rel=1e-5)
    expected = (same["policy_loss"] + 0.5 * same["value_loss"] - 0.01 * same["entropy"])
    assert float(same["loss"]) == pytest.approx(float(expected), rel=1e-6)
    # Old log-probs 1 lower: ratio e > 1.2, clipped where A > 0, not where A < 0.
    with torch.no_grad():
        far = PpoLoss(policy, observations=obs, actions=actions,
                      old_log_probs=log_probs - 1.0, advantages=advantages, returns=returns,
                      config=config)
    surrogate = torch.where(advantages > 0, 1.2 * advantages, np.e * advantages)
    assert float(far["policy_loss"]) == pytest.approx(-float(surrogate.mean()), rel=1e-5)
    assert float(far["clip_fraction"]) == 1.0
    policy.zero_grad()
    positive = advantages > 0
    PpoLoss(policy, observations=obs[positive], actions=actions[positive],
            old_log_probs=log_probs[positive] - 1.0, advantages=advantages[positive],
            returns=returns[positive], config=PpoConfig(value_coef=0.0))["policy_loss"].backward()
    assert float(policy.actor[-1].weight.grad.abs().max()) == 0.0  # clipped: no gradient


def test_reward_follows_equation_five():
    obs = {"orientation_residue": np.array([0.0, 0.3, 0.4]),
           "joint_residues": np.full(22, 0.1),
           "object_0_residue": np.array([0.03, 0.04, 0.0, 1.0, 1.0, 1.0]),
           "object_1_residue": np.zeros(6)}
    config = RewardConfig()
    reward, success = LiftReward(heights=np.array([0.16, 0.10]), observation=obs, config=config)
    assert not success
    assert reward == pytest.approx(10 * 0.10 - 0.5 * 0.5 - 0.5 * 0.1 - 5 * 0.05)
    reward, success = LiftReward(heights=np.array([0.30, 0.20]), observation=obs, config=config)
    assert success  # the lift term saturates at 15 cm, the bonus is added
    assert reward == pytest.approx(10 * 0.15 + 2.0 - 0.25 - 0.05 - 0.25)


def test_rollout_worker_collects_real_transitions_in_the_floating_station():
    config = _TinyConfig()
    worker = RolloutWorker(config, seed=1)
    torch.manual_seed(0)
    policy = LiftPolicy(config.policy)
    batch = worker.Collect(PolicyWeights(policy), steps=3, seed=5)
    # 0.1 s at 50 Hz: updates at 0, 0.02, ..., 0.1, so 5 rewarded transitions.
    assert len(batch) == 5 and batch.observations.shape == (5, 230)
    assert batch.actions.shape == (5, 24) and np.all(np.isfinite(batch.rewards))
    np.testing.assert_allclose(batch.next_values[:-1], batch.values[1:])
    assert list(batch.episode_ends) == [False] * 4 + [True]
    assert batch.episode_successes == [False] and abs(batch.episode_min_heights[0]) < 0.02
    again = RolloutWorker(config, seed=1).Collect(PolicyWeights(policy), steps=3, seed=5)
    np.testing.assert_array_equal(batch.actions, again.actions)  # seeded end to end


def test_rollouts_with_held_actions_record_one_transition_per_action():
    config = _TinyConfig()
    config.policy.action_hold_s = 0.06
    config.rollout.episode_s = 0.12
    torch.manual_seed(0)
    policy = LiftPolicy(config.policy)
    batch = RolloutWorker(config, seed=1).Collect(PolicyWeights(policy), steps=1, seed=5)
    # Actions at 0, 0.06 and 0.12 (the last one only rewards the one before it).
    assert len(batch) == 2 and list(batch.episode_ends) == [False, True]
    assert np.abs(batch.actions[1] - batch.actions[0]).min() > 0
    config.rollout.episode_s = 0.1  # not a whole number of holds
    with pytest.raises(TrainingError, match="action_hold_s"):
        RolloutWorker(config, seed=1)


def test_residual_rollouts_start_from_the_model_based_lift():
    pregrasp = LoadPreGrasps(FIXTURE)[CUBE_AND_CYLINDER]  # the model-based controller lifts it
    heights = {}
    for residual in (True, False):
        config = PpoTrainConfig(policy=PolicyConfig(hidden_sizes=[32], residual=residual),
                                rollout=RolloutConfig(pregrasps=FIXTURE), num_workers=1)
        torch.manual_seed(0)
        policy = LiftPolicy(config.policy)
        with torch.no_grad():
            policy.actor[-1].weight.zero_()  # mean action 0; actions sampled around it
        worker = RolloutWorker(config, seed=1, pregrasps=[pregrasp])
        batch = worker.Collect(PolicyWeights(policy), steps=10, seed=3)
        assert len(batch) == 90 and batch.episode_ends[-1]  # one 1.8 s episode at 50 Hz
        heights[residual] = batch.episode_min_heights[0]
        if residual:  # the reward follows the objects up: w_lift * ~0.14 m at the end
            assert batch.rewards[-10:].mean() - batch.rewards[:10].mean() > 1.0
    assert heights[True] > 0.10  # both objects lifted on the reference controller
    assert heights[False] < 0.02  # alone, the untrained policy lifts nothing


def test_curriculum_draws_imprecise_pregrasps_on_its_schedule():
    curriculum = CurriculumConfig(enabled=True, phase_starts=[2, 4],
                                  imprecise_fractions=[0.0, 0.5, 0.9])
    assert [CurriculumPhase(curriculum, i) for i in range(6)] == [1, 1, 2, 2, 3, 3]
    assert [ImpreciseFraction(curriculum, i) for i in (0, 2, 5)] == [0.0, 0.5, 0.9]
    assert CurriculumPhase(CurriculumConfig(), 1000) == 1  # off by default
    worker = RolloutWorker(_TinyConfig(curriculum=curriculum), seed=1)
    for iteration in (0, 3, 5):
        draws = [worker.DrawEpisode(ImpreciseFraction(curriculum, iteration))
                 for _ in range(400)]
        imprecise = [d for d in draws if d[2]]
        expected = ImpreciseFraction(curriculum, iteration)
        assert len(imprecise) / 400 == pytest.approx(expected, abs=0.06)
        assert all(d[1] is None for d in draws if not d[2])  # synthetic: as synthesised
        for _, perturbation, _ in imprecise:  # objects moved by up to 10 mm, nothing else
            moved = np.linalg.norm(perturbation.offsets_m, axis=1)
            assert np.all(moved <= 0.01) and np.all(moved > 0)
            assert perturbation.friction is None and perturbation.mass_scale == [1.0, 1.0]
    # An imprecise episode runs with its objects moved and the pre-grasp's goals.
    weights = PolicyWeights(LiftPolicy(_TinyConfig().policy))
    moved = worker.Collect(weights, steps=3, seed=5, imprecise_fraction=1.0)
    synthetic = worker.Collect(weights, steps=3, seed=5, imprecise_fraction=0.0)
    assert moved.episode_imprecise == [True] and synthetic.episode_imprecise == [False]
    assert not np.allclose(moved.observations[0], synthetic.observations[0])
    with pytest.raises(CurriculumError, match="phase_starts"):
        PpoTrainConfig.from_yaml(_TinyConfig(curriculum=CurriculumConfig(
            phase_starts=[5, 2])).to_yaml())


def test_train_writes_a_loadable_checkpoint_and_resumes(tmp_path):
    out = tmp_path / "run"
    Train(config=_TinyConfig(iterations=1), out_dir=out, log=lambda line: None)
    Train(config=_TinyConfig(iterations=2), out_dir=out, log=lambda line: None)
    rows = list(csv.DictReader(open(out / "log.csv")))
    assert [int(r["iteration"]) for r in rows] == [1, 2]
    assert [int(r["env_steps"]) for r in rows] == [5, 10]
    assert [r["curriculum_phase"] for r in rows] == ["1", "1"]  # no curriculum: phase 1
    assert json.loads((out / "state.json").read_text())["iteration"] == 2
    policy = LoadPolicyCheckpoint(out)
    assert float(policy.obs_count) == pytest.approx(10, abs=1e-3)  # normaliser saw both
    evaluation = EvaluatePolicy(policy, config=_TinyConfig())
    assert evaluation["episodes"] == 8  # the fixture's two-object pre-grasps, 0.1 s each
    assert evaluation["success_rate"] == 0.0 and len(evaluation["min_heights_m"]) == 8
    with pytest.raises(TrainingError, match="another configuration"):
        Train(config=_TinyConfig(iterations=3, seed=9), out_dir=out, log=lambda line: None)


def test_train_app_sets_the_action_hold_of_a_new_run(tmp_path, capsys):
    from apps.train_policy import main
    common = ["--iterations", "1", "--steps-per-iteration", "2", "--workers", "1",
              "--pregrasps", FIXTURE, "--hidden", "8", "--minibatch-size", "2",
              "--action-hold-s", "0.06"]
    assert main(["--out", str(tmp_path / "run"), "--episode-s", "0.12", *common]) == 0
    saved = PpoTrainConfig.from_yaml((tmp_path / "run" / "train_config.yaml").read_text())
    assert saved.policy.action_hold_s == 0.06
    assert LoadPolicyCheckpoint(tmp_path / "run").config.hold_updates == 3
    assert main(["--out", str(tmp_path / "bad"), "--episode-s", "0.1", *common]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "whole number of policy.action_hold_s" in err
    assert err.strip().splitlines()[-1].startswith("train_policy: error: ")


def test_train_app_reports_a_missing_config_in_one_line_with_status_2(tmp_path, capsys):
    from apps.train_policy import main
    assert main(["--out", str(tmp_path / "run"), "--config", str(tmp_path / "none.yaml")]) == 2
    assert capsys.readouterr().err == (f"train_policy: error: cannot read the configuration "
                                       f"file {tmp_path / 'none.yaml'}: No such file or "
                                       f"directory\n")
