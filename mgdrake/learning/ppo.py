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

``Train`` runs iterations of collect (``mgdrake.learning.rollout`` workers) / update, and
after each one writes the checkpoint (``policy.safetensors`` + ``config.yaml``, what
``LiftPolicySystem`` loads), the optimiser state, ``state.json`` and a row of ``log.csv``
(including the iteration's curriculum phase, ``mgdrake.learning.curriculum``). Calling it
again on the same directory resumes from the last completed iteration.
"""

import csv
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from pydrake.common.yaml import yaml_dump_typed
from safetensors.torch import save_file

from mgdrake.diffusion.checkpoint import LoadOptimizerTensors, OptimizerTensors
from mgdrake.errors import MgdrakeError
from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.learning.curriculum import CurriculumConfig, CurriculumPhase, ImpreciseFraction
from mgdrake.lifting.policy import (
    LiftPolicy,
    LoadPolicyWeights,
    PolicyCheckpointError,
    PolicyConfig,
    SavePolicyCheckpoint,
)
from mgdrake.tensor_files import ReadTensorFile
from mgdrake.typed_yaml import LoadTypedYaml

TRAIN_CONFIG_NAME = "train_config.yaml"
STATE_NAME = "state.json"
OPTIMIZER_NAME = "optimizer.safetensors"
LOG_NAME = "log.csv"
LOG_FIELDS = ("iteration", "env_steps", "episodes", "mean_step_reward", "mean_return",
              "success_rate", "mean_min_height_m", "policy_loss", "value_loss", "entropy",
              "approx_kl", "clip_fraction", "collect_s", "update_s", "curriculum_phase",
              "imprecise_fraction", "imprecise_episodes")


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
class TrainConfig:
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
    def from_yaml(text: str) -> "TrainConfig":
        """Parses a config written by ``to_yaml`` (or by hand)."""
        config = LoadTypedYaml(TrainConfig, text, error=TrainingError, what="TrainConfig")
        config.policy.Validate()
        config.curriculum.Validate()
        if config.policy.variant != "teacher":
            raise TrainingError("PPO trains the teacher (its reward needs object states); "
                                "the student is distilled from it")
        if config.iterations < 0 or config.steps_per_iteration < 1 or config.num_workers < 1:
            raise TrainingError("iterations, steps_per_iteration and num_workers must be "
                                "positive")
        return config


def _AtomicWrite(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _SaveTrainingState(out_dir: Path, *, policy: LiftPolicy, optimizer: torch.optim.Optimizer,
                       iteration: int, env_steps: int) -> None:
    # Weights first, then optimiser, then state.json: state.json names a complete iteration.
    SavePolicyCheckpoint(out_dir, policy=policy, metadata={"iteration": str(iteration)})
    tensors, groups = OptimizerTensors(optimizer)
    tmp = out_dir / f".{OPTIMIZER_NAME}.tmp"
    save_file({k: v.contiguous() for k, v in tensors.items()}, str(tmp),
              metadata={"iteration": str(iteration)})
    os.replace(tmp, out_dir / OPTIMIZER_NAME)
    _AtomicWrite(out_dir / STATE_NAME, json.dumps(
        {"iteration": iteration, "env_steps": env_steps, "optimizer_groups": groups}, indent=1))


def _Resume(out_dir: Path, policy: LiftPolicy, optimizer: torch.optim.Optimizer
            ) -> tuple[int, int]:
    state = json.loads((out_dir / STATE_NAME).read_text())
    iteration = int(state["iteration"])
    tensors = {}
    for name in ("policy.safetensors", OPTIMIZER_NAME):
        tensors[name], metadata = ReadTensorFile(out_dir / name)
        if metadata.get("iteration") != str(iteration):
            raise TrainingError(f"{out_dir / name} is not from iteration {iteration} "
                                f"(state.json): the directory is inconsistent; delete it "
                                f"to start over")
    LoadPolicyWeights(policy, tensors["policy.safetensors"], where=f"weights in {out_dir}")
    LoadOptimizerTensors(optimizer, tensors[OPTIMIZER_NAME], state["optimizer_groups"])
    return iteration, int(state["env_steps"])


def Train(*, config: TrainConfig, out_dir: Path, ray_address: str | None = None,
          log=print) -> Path:
    """Trains (or resumes training) the teacher; returns the checkpoint directory.

    Args:
        config: the run's configuration (saved as ``train_config.yaml``; a resumed run must
            use the same one, except for ``iterations``).
        out_dir: the checkpoint directory (see the module docstring).
        ray_address: run the workers as Ray actors ("local": a Ray instance started
            here; else a cluster address); None: local processes.
        log: called with one line per iteration.

    Raises:
        TrainingError: the directory holds another run's config or an inconsistent state.
    """
    from mgdrake.learning.rollout import MakeWorkerPool  # rollout imports this module

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    config_path = out_dir / TRAIN_CONFIG_NAME
    if config_path.is_file():
        saved = TrainConfig.from_yaml(config_path.read_text())
        saved.iterations = config.iterations  # a resumed run may go on for longer
        if saved != config:
            raise TrainingError(f"{out_dir} holds a run with another configuration "
                                f"({config_path}); use a new --out or the same config "
                                f"(only iterations may change)")
    _AtomicWrite(config_path, config.to_yaml())
    torch.manual_seed(config.seed)
    policy = LiftPolicy(config.policy)
    optimizer = torch.optim.Adam(policy.parameters(), lr=config.ppo.learning_rate)
    iteration, env_steps = 0, 0
    if (out_dir / STATE_NAME).is_file():
        try:
            iteration, env_steps = _Resume(out_dir, policy, optimizer)
        except (OSError, KeyError, ValueError, PolicyCheckpointError) as e:
            raise TrainingError(f"cannot resume from {out_dir}: {e}") from e
        log(f"resumed {out_dir} at iteration {iteration} ({env_steps} env steps)")
    log_path = out_dir / LOG_NAME
    if not log_path.is_file():
        with open(log_path, "w", newline="") as f:
            csv.writer(f).writerow(LOG_FIELDS)
    with open(log_path, newline="") as f:  # a run begun before a column was added keeps its
        log_fields = next(csv.reader(f))    # header: new columns are left out of its rows
    with MakeWorkerPool(config=config, ray_address=ray_address) as pool:
        while iteration < config.iterations:
            generator = torch.Generator().manual_seed(config.seed * 100003 + iteration)
            start = time.perf_counter()
            phase = CurriculumPhase(config.curriculum, iteration)
            fraction = ImpreciseFraction(config.curriculum, iteration)
            batch = pool.Collect(policy, steps=config.steps_per_iteration, iteration=iteration,
                                 imprecise_fraction=fraction)
            collect_s = time.perf_counter() - start
            stats = PpoUpdate(policy, optimizer, batch, config=config.ppo, generator=generator)
            iteration += 1
            env_steps += len(batch)
            _SaveTrainingState(out_dir, policy=policy, optimizer=optimizer,
                               iteration=iteration, env_steps=env_steps)
            row = {"iteration": iteration, "env_steps": env_steps,
                   "episodes": len(batch.episode_returns),
                   "mean_step_reward": float(batch.rewards.mean()),
                   "mean_return": float(np.mean(batch.episode_returns or [np.nan])),
                   "success_rate": float(np.mean(batch.episode_successes or [np.nan])),
                   "mean_min_height_m": float(np.mean(batch.episode_min_heights or [np.nan])),
                   **{k: stats.get(k, np.nan) for k in ("policy_loss", "value_loss", "entropy",
                                                        "approx_kl", "clip_fraction")},
                   "collect_s": collect_s, "update_s": time.perf_counter() - start - collect_s,
                   "curriculum_phase": phase, "imprecise_fraction": fraction,
                   "imprecise_episodes": int(np.sum(batch.episode_imprecise))}
            with open(log_path, "a", newline="") as f:
                csv.writer(f).writerow([row.get(k, "") for k in log_fields])
            log(json.dumps({k: round(v, 4) if isinstance(v, float) else v
                            for k, v in row.items()}))
    return out_dir

