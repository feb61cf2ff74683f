"""Diffusion checkpoints: safetensors weights, YAML config, JSON training state. No pickles.

A checkpoint directory is::

    DIR/
      config.yaml             DiffusionConfig (yaml_load_typed)
      weights.safetensors     EMA weights (+ normaliser buffers): what the sampler loads
      MODEL_CARD.md, log.csv  written by the training app
      state.json              {"step", "dir", "optimizer_groups", ...}: the resume point
      train_state-<step>/     model.safetensors (raw weights), ema.safetensors,
                              optimizer.safetensors (AdamW moments as flat tensors)

Writes are crash safe (each file by ``mgdrake.run_dir.AtomicWrite``): a new
``train_state-<step>`` directory is written in full first, then ``state.json`` is replaced to
point at it, then ``weights.safetensors``; older state directories are removed last. A crash
at any point leaves a consistent resume point. Loading checks every file's recorded step
against ``state.json``.
"""

import shutil
from pathlib import Path

import torch
from safetensors.torch import save

from mgdrake import run_dir
from mgdrake.diffusion.config import CheckpointError, DiffusionConfig, DiffusionError
from mgdrake.tensor_files import TENSOR_FILE_ERRORS, ReadTensorFile

CONFIG_NAME = "config.yaml"
WEIGHTS_NAME = "weights.safetensors"
STATE_NAME = run_dir.STATE_NAME
FORMAT = "mgdrake.diffusion/1"
_STATE_PREFIX = "train_state-"


def TrainHint(out_dir: Path) -> str:
    """The command that creates a checkpoint, for error messages."""
    return (f"train one with `.venv/bin/python apps/train_diffusion.py --data data/graspem "
            f"--out {out_dir}`")


def _SaveTensors(path: Path, tensors: dict[str, torch.Tensor], step: int) -> None:
    run_dir.AtomicWrite(path, save({k: v.detach().contiguous().cpu() for k, v in tensors.items()},
                                   metadata={"format": FORMAT, "step": str(step)}))


def _LoadTensors(path: Path, step: int | None) -> dict[str, torch.Tensor]:
    if not path.is_file():
        raise CheckpointError(f"checkpoint file {path} is missing")
    try:
        tensors, metadata = ReadTensorFile(path)
    except TENSOR_FILE_ERRORS as e:
        raise CheckpointError(f"checkpoint file {path} is corrupt: {e}") from e
    if metadata.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not an mgdrake diffusion file "
                              f"(format {metadata.get('format')!r}, expected {FORMAT!r})")
    if step is not None and metadata.get("step") != str(step):
        raise CheckpointError(f"{path} is from step {metadata.get('step')}, but the "
                              f"checkpoint is at step {step}: it is incomplete")
    return tensors


def OptimizerTensors(optimizer: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor],
                                                                 list[dict]]:
    """An optimiser's state as flat tensors (``state.<param>.<name>``) and JSON groups."""
    state = optimizer.state_dict()
    tensors = {}
    for index, entry in state["state"].items():
        for name, value in entry.items():
            tensors[f"state.{index}.{name}"] = torch.as_tensor(value)
    return tensors, state["param_groups"]


def LoadOptimizerTensors(optimizer: torch.optim.Optimizer, tensors: dict[str, torch.Tensor],
                         groups: list[dict]) -> None:
    """Restores what ``OptimizerTensors`` saved."""
    state: dict[int, dict[str, torch.Tensor]] = {}
    for key, value in tensors.items():
        _, index, name = key.split(".", 2)
        state.setdefault(int(index), {})[name] = value
    try:
        optimizer.load_state_dict({"state": state, "param_groups": groups})
    except (ValueError, KeyError) as e:
        raise CheckpointError(f"optimizer state does not fit this model: {e}") from e


def SaveCheckpoint(out_dir: Path, *, config: DiffusionConfig, model: torch.nn.Module,
                   ema: torch.nn.Module, optimizer: torch.optim.Optimizer, step: int,
                   extra: dict | None = None) -> None:
    """Writes a resumable checkpoint (see the module docstring for the order of writes)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    run_dir.AtomicWrite(out_dir / CONFIG_NAME, config.to_yaml())
    state_dir = out_dir / f"{_STATE_PREFIX}{step:08d}"
    state_dir.mkdir(exist_ok=True)
    _SaveTensors(state_dir / "model.safetensors", model.state_dict(), step)
    _SaveTensors(state_dir / "ema.safetensors", ema.state_dict(), step)
    optimizer_tensors, groups = OptimizerTensors(optimizer)
    _SaveTensors(state_dir / "optimizer.safetensors", optimizer_tensors, step)
    state = {"format": FORMAT, "step": int(step), "dir": state_dir.name,
             "optimizer_groups": groups, **(extra or {})}
    run_dir.WriteState(out_dir, state)
    _SaveTensors(out_dir / WEIGHTS_NAME, ema.state_dict(), step)
    for old in out_dir.glob(f"{_STATE_PREFIX}*"):
        if old.name != state_dir.name:
            shutil.rmtree(old, ignore_errors=True)


def ReadState(out_dir: Path) -> dict | None:
    """The ``state.json`` of a checkpoint directory, or None when there is none.

    Raises:
        CheckpointError: it exists but is unreadable.
    """
    path = Path(out_dir) / STATE_NAME
    try:
        state = run_dir.ReadState(out_dir)
        if state is not None:
            int(state["step"]), str(state["dir"])
    except run_dir.RunDirError as e:
        raise CheckpointError(f"{e}; delete {out_dir} to start over") from e
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(f"{path} is corrupt ({e}); delete {out_dir} to start over") from e
    return state


def LoadTrainingState(out_dir: Path, *, model: torch.nn.Module, ema: torch.nn.Module,
                      optimizer: torch.optim.Optimizer) -> dict:
    """Restores model, EMA and optimiser from the last checkpoint; returns ``state.json``.

    Raises:
        CheckpointError: there is no checkpoint, or it is incomplete or corrupt.
    """
    state = ReadState(out_dir)
    if state is None:
        raise CheckpointError(f"no training state in {out_dir}; {TrainHint(out_dir)}")
    step, state_dir = int(state["step"]), Path(out_dir) / state["dir"]
    LoadStateDict(model, _LoadTensors(state_dir / "model.safetensors", step), state_dir)
    LoadStateDict(ema, _LoadTensors(state_dir / "ema.safetensors", step), state_dir)
    LoadOptimizerTensors(optimizer, _LoadTensors(state_dir / "optimizer.safetensors", step),
                         state["optimizer_groups"])
    return state


def LoadStateDict(module: torch.nn.Module, tensors: dict[str, torch.Tensor],
                  where: Path) -> None:
    """Loads weights into ``module``, with a clear error when they do not fit it."""
    try:
        module.load_state_dict(tensors)
    except RuntimeError as e:
        raise CheckpointError(f"weights in {where} do not fit the model of its config.yaml: "
                              f"{e}") from e


def LoadSamplerWeights(checkpoint_dir: Path) -> tuple[DiffusionConfig, dict[str, torch.Tensor]]:
    """The config and EMA weights the sampler needs.

    Raises:
        CheckpointError: missing or corrupt, with how to train one.
    """
    checkpoint_dir = Path(checkpoint_dir)
    if not (checkpoint_dir / CONFIG_NAME).is_file() or not (
            checkpoint_dir / WEIGHTS_NAME).is_file():
        raise CheckpointError(f"no diffusion checkpoint in {checkpoint_dir} (needs "
                              f"{CONFIG_NAME} and {WEIGHTS_NAME}); {TrainHint(checkpoint_dir)}")
    try:
        config = DiffusionConfig.Load(checkpoint_dir / CONFIG_NAME)
        weights = _LoadTensors(checkpoint_dir / WEIGHTS_NAME, None)
    except (CheckpointError, DiffusionError) as e:
        raise CheckpointError(f"{e}; {TrainHint(checkpoint_dir)}") from e
    return config, weights
