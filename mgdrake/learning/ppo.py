"""Goal-conditioned PPO for the lifting teacher (paper Sec. III-A): reward, GAE, loss, loop.

Reward, Eq. (5), per control step (50 Hz), from the state that the last action led to:

    r = w_lift * r_lift + w_succ * 1_succ + w_r * r_r + w_q * r_q + w_obj * r_obj

- r_lift = min_j h_j, each object's rise above its start [m], clipped to [-0.05, 0.15] so
  flinging an object higher than the success height earns nothing more;
- 1_succ = 1 when every object is at least ``success_height_m`` (15 cm) above its start;
- r_r = -|orientation_residue| (the palm's rotation from its pre-grasp orientation) [rad];
- r_q = -mean_k |joint_residues_k| (finger joints from the pre-grasp joints) [rad];
- r_obj = -sum_j |p_HOj - p_HOj_goal| (each object's position in the palm frame from its
  pre-grasp position; the teacher's ``object_{j}_residue``) [m].

Default weights (``RewardConfig``): w_lift 10, w_succ 2, w_r 0.5, w_q 0.5, w_obj 5: a full
15 cm lift is worth 1.5 + 2 per step, about ten times a 2 cm object slip or a 0.3 rad
rotation. The paper does not give its weights; these are ours.

Episodes end only at the time limit, so the last state is bootstrapped with its value
(``RolloutBatch.next_values``); GAE stops at episode ends. The loss is PPO's clipped
surrogate plus a value loss minus an entropy bonus.

The training loop that collects rollouts and applies these updates is
``mgdrake.learning.train_ppo.Train``.
"""

from dataclasses import dataclass, field

import numpy as np
import torch
from pydrake.common.yaml import yaml_dump_typed

from mgdrake.errors import MgdrakeError
from mgdrake.learning.curriculum import CurriculumConfig
from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.lifting.policy import (
    LiftPolicy,
    PolicyConfig,
)
from mgdrake.typed_yaml import LoadTypedYaml


class TrainingError(MgdrakeError, ValueError):
    """A PPO configuration or training directory is invalid."""


@dataclass
class RewardConfig:
    """Weights and thresholds of Eq. (5) (see the module docstring).

    Attributes:
        lift: w_lift, per metre of the lowest object's rise.
        success: w_succ, the bonus while every object is above ``success_height_m``.
        rotation: w_r, per radian of palm rotation from the pre-grasp.
        joints: w_q, per radian of mean finger-joint deviation from the pre-grasp.
        objects: w_obj, per metre of summed object displacement in the palm frame.
        success_height_m: the success bonus's height [m] (the paper: 15 cm).
    """

    lift: float = 10.0
    success: float = 2.0
    rotation: float = 0.5
    joints: float = 0.5
    objects: float = 5.0
    success_height_m: float = 0.15


def LiftReward(*, heights: np.ndarray, observation: dict[str, np.ndarray],
               config: RewardConfig) -> tuple[float, bool]:
    """(Eq. (5)'s reward, success) for one step.

    Args:
        heights: each object's rise above its start [m].
        observation: a teacher observation (``ObservationBuilder.Compute``'s dict).
        config: the weights.
    """
    heights = np.asarray(heights, float)
    success = bool(np.all(heights >= config.success_height_m))
    r_lift = float(np.clip(heights.min(), -0.05, config.success_height_m))
    r_r = -float(np.linalg.norm(observation["orientation_residue"]))
    r_q = -float(np.mean(np.abs(observation["joint_residues"])))
    r_obj = -sum(float(np.linalg.norm(observation[f"object_{j}_residue"][:3]))
                 for j in range(len(heights)))
    reward = (config.lift * r_lift + config.success * success + config.rotation * r_r
              + config.joints * r_q + config.objects * r_obj)
    return reward, success


@dataclass
class PpoConfig:
    """PPO's hyper-parameters.

    Attributes:
        gamma: discount per control step.
        gae_lambda: GAE's lambda.
        clip: the surrogate's ratio clip epsilon.
        learning_rate: Adam's step size.
        epochs: passes over each iteration's batch.
        minibatch_size: transitions per gradient step.
        value_coef: weight of the value loss.
        entropy_coef: weight of the entropy bonus.
        max_grad_norm: gradient-norm clip.
    """

    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2
    learning_rate: float = 3e-4
    epochs: int = 4
    minibatch_size: int = 256
    value_coef: float = 0.5
    entropy_coef: float = 0.0
    max_grad_norm: float = 1.0


@dataclass
class RolloutBatch:
    """Transitions from one or more episodes, in time order within each episode.

    Attributes:
        observations: (T, n) raw observation vectors.
        actions: (T, 24) sampled (unclipped) actions.
        log_probs: (T,) their log-probabilities under the collecting policy.
        values: (T,) the critic's values of the observations.
        next_values: (T,) the critic's value of the next observation (bootstrap).
        rewards: (T,) Eq. (5) rewards.
        episode_ends: (T,) True on an episode's last transition.
        episode_returns: undiscounted return of each finished episode.
        episode_successes: whether each episode ended with every object lifted.
        episode_min_heights: the lowest object's final rise in each episode [m].
        episode_imprecise: whether each episode started from an imprecise pre-grasp (its
            objects moved; ``mgdrake.learning.curriculum``).
    """

    observations: np.ndarray
    actions: np.ndarray
    log_probs: np.ndarray
    values: np.ndarray
    next_values: np.ndarray
    rewards: np.ndarray
    episode_ends: np.ndarray
    episode_returns: list[float] = field(default_factory=list)
    episode_successes: list[bool] = field(default_factory=list)
    episode_min_heights: list[float] = field(default_factory=list)
    episode_imprecise: list[bool] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.rewards)

    @staticmethod
    def Concatenate(batches: list["RolloutBatch"]) -> "RolloutBatch":
        """One batch holding every transition and episode of ``batches``."""
        arrays = {name: np.concatenate([getattr(b, name) for b in batches])
                  for name in ("observations", "actions", "log_probs", "values",
                               "next_values", "rewards", "episode_ends")}
        lists = {name: sum((getattr(b, name) for b in batches), [])
                 for name in ("episode_returns", "episode_successes", "episode_min_heights",
                              "episode_imprecise")}
        return RolloutBatch(**arrays, **lists)


def Gae(*, rewards: np.ndarray, values: np.ndarray, next_values: np.ndarray,
        episode_ends: np.ndarray, gamma: float, gae_lambda: float
        ) -> tuple[np.ndarray, np.ndarray]:
    """(advantages, returns) by generalised advantage estimation.

    delta_t = r_t + gamma V(s_t+1) - V(s_t) (every end is a time limit, so V(s_t+1) is
    always bootstrapped); A_t = delta_t + gamma lambda A_t+1, restarted at episode ends;
    returns = A + V.
    """
    advantages = np.zeros(len(rewards))
    running = 0.0
    for t in reversed(range(len(rewards))):
        if episode_ends[t]:
            running = 0.0
        delta = rewards[t] + gamma * next_values[t] - values[t]
        running = delta + gamma * gae_lambda * running
        advantages[t] = running
    return advantages, advantages + np.asarray(values, float)


def PpoLoss(policy: LiftPolicy, *, observations: torch.Tensor, actions: torch.Tensor,
            old_log_probs: torch.Tensor, advantages: torch.Tensor, returns: torch.Tensor,
            config: PpoConfig) -> dict[str, torch.Tensor]:
    """PPO's losses on a minibatch (advantages already normalised by the caller).

    Returns:
        ``loss`` (what to minimise), ``policy_loss`` (the negated clipped surrogate),
        ``value_loss`` (mean squared error to the returns), ``entropy``, ``approx_kl``
        (mean of old minus new log-probability) and ``clip_fraction``.
    """
    distribution, values = policy.Distribution(observations)
    log_probs = distribution.log_prob(actions).sum(-1)
    ratio = torch.exp(log_probs - old_log_probs)
    surrogate = torch.min(ratio * advantages,
                          torch.clamp(ratio, 1 - config.clip, 1 + config.clip) * advantages)
    policy_loss = -surrogate.mean()
    value_loss = ((values - returns) ** 2).mean()
    entropy = distribution.entropy().sum(-1).mean()
    loss = policy_loss + config.value_coef * value_loss - config.entropy_coef * entropy
    with torch.no_grad():
        approx_kl = (old_log_probs - log_probs).mean()
        clip_fraction = ((ratio - 1).abs() > config.clip).float().mean()
    return {"loss": loss, "policy_loss": policy_loss, "value_loss": value_loss,
            "entropy": entropy, "approx_kl": approx_kl, "clip_fraction": clip_fraction}


def PpoUpdate(policy: LiftPolicy, optimizer: torch.optim.Optimizer, batch: RolloutBatch, *,
              config: PpoConfig, generator: torch.Generator) -> dict[str, float]:
    """``epochs`` passes of minibatch PPO, then merges the batch into the normaliser.

    The normaliser changes only after the update, so the first minibatch's ratio is 1.
    Returns the last epoch's mean of every ``PpoLoss`` entry.
    """
    advantages, returns = Gae(rewards=batch.rewards, values=batch.values,
                              next_values=batch.next_values, episode_ends=batch.episode_ends,
                              gamma=config.gamma, gae_lambda=config.gae_lambda)
    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    tensors = [torch.as_tensor(x, dtype=torch.float32) for x in (
        batch.observations, batch.actions, batch.log_probs, advantages, returns)]
    policy.train()
    stats: dict[str, list[float]] = {}
    for _ in range(config.epochs):
        stats = {}
        order = torch.randperm(len(batch), generator=generator)
        for start in range(0, len(batch), config.minibatch_size):
            index = order[start:start + config.minibatch_size]
            obs, act, old, adv, ret = (t[index] for t in tensors)
            losses = PpoLoss(policy, observations=obs, actions=act, old_log_probs=old,
                             advantages=adv, returns=ret, config=config)
            optimizer.zero_grad()
            losses["loss"].backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), config.max_grad_norm)
            optimizer.step()
            for name, value in losses.items():
                stats.setdefault(name, []).append(float(value.detach()))
    policy.eval()
    policy.UpdateNormalizer(batch.observations)
    return {name: float(np.mean(values)) for name, values in stats.items()}


@dataclass
class RolloutConfig:
    """What rollout workers simulate.

    Attributes:
        pregrasps: a pre-grasp YAML file or a Grasp'Em dataset directory
            (``LoadPreGraspsFrom``); episodes start from those with
            ``PolicyConfig.num_objects`` objects, drawn uniformly.
        hand: "floating" (the paper's protocol; the only variant trained so far).
        episode_s: simulated seconds per episode [s].
        controller: a residual policy's reference, run as the ``model_based``
            ``LiftController`` (its squeeze-lift-hold timeline: 1.8 s by default, the
            default ``episode_s``); unused without ``PolicyConfig.residual``.
    """

    pregrasps: str = "tests/data/pregrasps_small.yaml"
    hand: str = "floating"
    episode_s: float = 1.8
    controller: LiftControllerConfig = field(default_factory=LiftControllerConfig)


@dataclass
class PpoTrainConfig:
    """One PPO training run.

    Attributes:
        policy: the network and its action mapping.
        ppo: PPO's hyper-parameters.
        reward: Eq. (5)'s weights.
        rollout: what the workers simulate.
        iterations: total collect/update iterations (a resumed run continues to this).
        steps_per_iteration: control steps collected per iteration, over all workers.
        num_workers: rollout worker processes (1: in this process).
        seed: seeds the network's initialisation, minibatch order and every worker.
        curriculum: the phases of synthetic and imprecise pre-grasps (Sec. III-C; off by
            default).
    """

    policy: PolicyConfig = field(default_factory=PolicyConfig)
    ppo: PpoConfig = field(default_factory=PpoConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    rollout: RolloutConfig = field(default_factory=RolloutConfig)
    iterations: int = 100
    steps_per_iteration: int = 4096
    num_workers: int = 2
    seed: int = 0
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)

    def to_yaml(self) -> str:
        """This config as YAML."""
        return yaml_dump_typed(self)

    @staticmethod
    def from_yaml(text: str) -> "PpoTrainConfig":
        """Parses a config written by ``to_yaml`` (or by hand)."""
        config = LoadTypedYaml(PpoTrainConfig, text, error=TrainingError, what="PpoTrainConfig")
        config.policy.Validate()
        config.curriculum.Validate()
        if config.policy.variant != "teacher":
            raise TrainingError("PPO trains the teacher (its reward needs object states); "
                                "the student is distilled from it")
        if config.iterations < 0 or config.steps_per_iteration < 1 or config.num_workers < 1:
            raise TrainingError("iterations, steps_per_iteration and num_workers must be "
                                "positive")
        return config
