"""The PPO training loop of the lifting teacher: collect, update, checkpoint, resume.

``Train`` runs iterations of collect (``mgdrake.learning.rollout`` workers) / update
(``mgdrake.learning.ppo``), and after each one writes the checkpoint (``policy.safetensors``
+ ``config.yaml``, what ``LiftPolicySystem`` loads), the optimiser state, ``state.json`` and
a row of ``log.csv`` (including the iteration's curriculum phase,
``mgdrake.learning.curriculum``). Calling it again on the same directory resumes from the
last completed iteration.
"""

import json
import time
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import save

from mgdrake.diffusion.checkpoint import LoadOptimizerTensors, OptimizerTensors
from mgdrake.learning.curriculum import CurriculumPhase, ImpreciseFraction
from mgdrake.learning.ppo import PpoTrainConfig, PpoUpdate, TrainingError
from mgdrake.learning.rollout import MakeWorkerPool
from mgdrake.lifting.policy import (
    LiftPolicy,
    LoadPolicyWeights,
    PolicyCheckpointError,
    SavePolicyCheckpoint,
)
from mgdrake.run_dir import (
    LOG_NAME,
    STATE_NAME,
    AtomicWrite,
    CsvLog,
    ReadState,
    WriteState,
)
from mgdrake.tensor_files import ReadTensorFile

TRAIN_CONFIG_NAME = "train_config.yaml"
OPTIMIZER_NAME = "optimizer.safetensors"
LOG_FIELDS = ("iteration", "env_steps", "episodes", "mean_step_reward", "mean_return",
              "success_rate", "mean_min_height_m", "policy_loss", "value_loss", "entropy",
              "approx_kl", "clip_fraction", "collect_s", "update_s", "curriculum_phase",
              "imprecise_fraction", "imprecise_episodes")


def _SaveTrainingState(out_dir: Path, *, policy: LiftPolicy, optimizer: torch.optim.Optimizer,
                       iteration: int, env_steps: int) -> None:
    # Weights first, then optimiser, then state.json: state.json names a complete iteration.
    SavePolicyCheckpoint(out_dir, policy=policy, metadata={"iteration": str(iteration)})
    tensors, groups = OptimizerTensors(optimizer)
    AtomicWrite(out_dir / OPTIMIZER_NAME, save({k: v.contiguous() for k, v in tensors.items()},
                                               metadata={"iteration": str(iteration)}))
    WriteState(out_dir, {"iteration": iteration, "env_steps": env_steps,
                         "optimizer_groups": groups})


def _Resume(out_dir: Path, policy: LiftPolicy, optimizer: torch.optim.Optimizer
            ) -> tuple[int, int]:
    state = ReadState(out_dir)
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


def Train(*, config: PpoTrainConfig, out_dir: Path, ray_address: str | None = None,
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
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    config_path = out_dir / TRAIN_CONFIG_NAME
    if config_path.is_file():
        saved = PpoTrainConfig.from_yaml(config_path.read_text())
        saved.iterations = config.iterations  # a resumed run may go on for longer
        if saved != config:
            raise TrainingError(f"{out_dir} holds a run with another configuration "
                                f"({config_path}); use a new --out or the same config "
                                f"(only iterations may change)")
    AtomicWrite(config_path, config.to_yaml())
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
    # A run begun before a column was added keeps its header (CsvLog).
    run_log = CsvLog(out_dir / LOG_NAME, LOG_FIELDS)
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
            run_log.Append(row)
            log(json.dumps({k: round(v, 4) if isinstance(v, float) else v
                            for k, v in row.items()}))
    return out_dir

