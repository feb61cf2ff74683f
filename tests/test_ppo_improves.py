"""Acceptance: a short, real PPO run (``Train`` in the floating station) improves the reward.

The fixture task: the fixture set's cube-and-cylinder pre-grasp, a residual policy on the
model-based ``LiftController`` whose lift is switched off (``lift_height_m = 0``: it
squeezes, then holds), 0.8 s episodes, and Eq. (5) with only its lift term. The reference
alone earns nothing, so the initial policy (mean action ~0) earns nothing either; the only
way to more reward is to learn to raise the base with the policy's own twist actions while
the reference holds the grasp. Eight iterations of 200 steps (about 20 s).
"""

import csv
from pathlib import Path

import numpy as np
import torch

from mgdrake.grasp.pregrasp import LoadPreGrasps, SavePreGrasps
from mgdrake.learning.ppo import PpoConfig, PpoTrainConfig, RewardConfig, RolloutConfig
from mgdrake.learning.rollout import EvaluatePolicy
from mgdrake.learning.train_ppo import Train
from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.lifting.policy import LiftPolicy, LoadPolicyCheckpoint, PolicyConfig

FIXTURE = Path(__file__).parent / "data" / "pregrasps_small.yaml"
CUBE_AND_CYLINDER = 4  # lifted by the model-based controller (tests/test_lift_episode_policy.py)
torch.set_num_threads(1)


def _FixtureConfig(pregrasps: str) -> PpoTrainConfig:
    return PpoTrainConfig(
        policy=PolicyConfig(hidden_sizes=[64, 64], residual=True, init_log_std=-1.5,
                            base_linear_speed_mps=0.5),
        ppo=PpoConfig(learning_rate=1e-3, minibatch_size=50, epochs=4),
        reward=RewardConfig(lift=10.0, success=0.0, rotation=0.0, joints=0.0, objects=0.0),
        rollout=RolloutConfig(pregrasps=pregrasps, episode_s=0.8, controller=LiftControllerConfig(
            lift_height_m=0.0, squeeze_s=0.3, lift_s=0.5, hold_s=0.0)),
        iterations=8, steps_per_iteration=200, num_workers=1, seed=0)


def test_ppo_learns_to_lift_on_a_reference_that_only_squeezes(tmp_path):
    pregrasps = tmp_path / "pregrasp.yaml"
    SavePreGrasps(pregrasps, [LoadPreGrasps(FIXTURE)[CUBE_AND_CYLINDER]])
    config = _FixtureConfig(str(pregrasps))
    torch.manual_seed(config.seed)  # Train's initial policy: the same seed, the same net
    before = EvaluatePolicy(LiftPolicy(config.policy).eval(), config=config)
    Train(config=config, out_dir=tmp_path / "run", log=lambda line: None)
    after = EvaluatePolicy(LoadPolicyCheckpoint(tmp_path / "run"), config=config)
    rewards = [float(row["mean_step_reward"])
               for row in csv.DictReader(open(tmp_path / "run" / "log.csv"))]
    # Measured (seeds 0, 1, 2): sampled step reward +0.06 from iteration 0 to the last two;
    # mean-action return -0.65 -> 4.6-6.7, the lower object raised 3.5-4.2 cm. The margins
    # are a third of that: a broken update (e.g. the advantage's sign flipped) fails them.
    assert np.mean(rewards[-2:]) > rewards[0] + 0.02, rewards
    assert after["mean_return"] > before["mean_return"] + 2.0, (before, after)
    assert after["min_heights_m"][0] > 0.015, after
