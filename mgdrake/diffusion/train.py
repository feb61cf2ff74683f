"""The diffusion training loop: resumable, deterministic by seed, CPU-friendly.

Every step's batch, point subsets, slot shuffles, timesteps and noise come from a generator
seeded with ``(train.seed, step)``, so a run resumed from a checkpoint takes exactly the
steps the uninterrupted run would have taken (the resume test checks the next-step loss).
``Trainer.Run`` writes ``log.csv`` rows (step, loss, validation loss of the EMA weights,
learning rate, seconds) and a checkpoint (``checkpoint.SaveCheckpoint``) every
``checkpoint_every`` steps, at the end, and on SIGTERM or Ctrl-C.
"""

import copy
import math
import signal
import time
from dataclasses import asdict
from pathlib import Path

import torch

from mgdrake.diffusion import checkpoint
from mgdrake.diffusion.config import CheckpointError, DiffusionConfig, DiffusionError
from mgdrake.diffusion.data import MakeBatch, SplitIndices, TrainingExamples
from mgdrake.diffusion.ddpm import EpsilonLoss, NoiseSchedule
from mgdrake.diffusion.model import GraspDiffusionModel
from mgdrake.run_dir import LOG_NAME, CsvLog, ReadCsvRows

LOG_FIELDS = ("step", "loss", "validation_loss", "learning_rate", "seconds")
_VALIDATION_SEED = 7_777_777


def LearningRate(config: DiffusionConfig, step: int) -> float:
    """Linear warm-up to ``learning_rate``, then a cosine decay to 10 % at ``train.steps``."""
    t = config.train
    if step < t.warmup_steps:
        return t.learning_rate * (step + 1) / t.warmup_steps
    progress = min(1.0, (step - t.warmup_steps) / max(1, t.steps - t.warmup_steps))
    return t.learning_rate * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * progress)))


def StepGenerator(seed: int, step: int) -> torch.Generator:
    """The random source of one training step."""
    return torch.Generator().manual_seed((seed * 1_000_003 + step) % (2**63 - 1))


def _ArchitectureDict(config: DiffusionConfig) -> dict:
    """The parts of a config a checkpoint's weights depend on (not the run's length)."""
    d = asdict(config)
    for key in ("steps", "checkpoint_every", "log_every", "threads"):
        d["train"].pop(key)
    return d


class Trainer:
    """Trains a ``GraspDiffusionModel`` on canonicalised examples, into a checkpoint dir.

    Args:
        config: the configuration; when ``out_dir`` holds a checkpoint, its config is used
            instead and may differ only in ``train.steps``, ``checkpoint_every``,
            ``log_every`` and ``threads``.
        examples: the training examples (``data.BuildExamples``).
        token_shape: the representation's token layout.
        out_dir: the checkpoint directory (resumed when it holds one).
        init_from: optional sampler checkpoint directory whose EMA weights (and normaliser)
            a new run starts from, to fine-tune it on more data; ignored when resuming.
            Its model must match ``config``'s (the ``train`` section may differ).

    Raises:
        DiffusionError: the config disagrees with the checkpoint's or with ``init_from``'s.
    """

    def __init__(self, *, config: DiffusionConfig, examples: TrainingExamples,
                 token_shape: tuple[int, int], out_dir: Path, init_from: Path | None = None):
        self.out_dir = Path(out_dir)
        state = checkpoint.ReadState(self.out_dir)
        if state is not None:
            saved = DiffusionConfig.Load(self.out_dir / checkpoint.CONFIG_NAME)
            if _ArchitectureDict(saved) != _ArchitectureDict(config):
                raise DiffusionError(
                    f"{self.out_dir} holds a checkpoint with a different config; resume it "
                    "with the same settings (only --steps may change) or use a new --out")
            saved.train.steps = config.train.steps
            saved.train.checkpoint_every = config.train.checkpoint_every
            saved.train.log_every = config.train.log_every
            saved.train.threads = config.train.threads
            config = saved
        self.config = config.Validate()
        torch.manual_seed(config.train.seed)
        self.examples = examples
        self.schedule = NoiseSchedule(config.schedule)
        self.model = GraspDiffusionModel(config, token_shape=token_shape)
        self.train_index, self.validation_index = SplitIndices(
            len(examples), fraction=config.train.validation_fraction, seed=config.train.seed)
        if len(self.train_index) == 0:
            raise DiffusionError("no training examples left after the validation split")
        self.model.normaliser.Fit(examples.x0[self.train_index])
        self.ema = copy.deepcopy(self.model).requires_grad_(False)
        self.optimizer = torch.optim.AdamW(self.model.parameters(),
                                           lr=config.train.learning_rate,
                                           weight_decay=config.train.weight_decay)
        self.step = 0
        self.seconds = 0.0
        self.init_from: str | None = None
        if state is not None:
            state = checkpoint.LoadTrainingState(self.out_dir, model=self.model, ema=self.ema,
                                                 optimizer=self.optimizer)
            self.step = int(state["step"])
            self.seconds = float(state.get("seconds", 0.0))
            self.init_from = state.get("init_from")
        elif init_from is not None:
            self._StartFrom(Path(init_from))
        self._stop = False
        self._log: CsvLog | None = None

    def _StartFrom(self, init_from: Path) -> None:
        """Loads ``init_from``'s EMA weights into the model and its EMA copy."""
        saved, weights = checkpoint.LoadSamplerWeights(init_from)
        model_of = lambda c: {k: v for k, v in _ArchitectureDict(c).items() if k != "train"}
        if model_of(saved) != model_of(self.config):
            raise DiffusionError(f"{init_from} holds a different model than this run's config; "
                                 "fine-tune it with its own config (--config "
                                 f"{init_from / checkpoint.CONFIG_NAME})")
        for module in (self.model, self.ema):
            checkpoint.LoadStateDict(module, weights, init_from)
        self.init_from = str(init_from)

    @property
    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.model.parameters())

    def Loss(self, model: GraspDiffusionModel, indices: torch.Tensor,
             generator: torch.Generator) -> torch.Tensor:
        """The epsilon loss of ``model`` on examples ``indices`` with a given random source."""
        batch = MakeBatch(self.examples, indices, generator=generator,
                          surface=self.config.denoiser.surface_features)
        condition = model.EncodeObjects(batch.points, batch.mask, batch.groups, batch.surface)
        return EpsilonLoss(lambda x, t: model(x, t, condition), self.schedule,
                           model.normaliser.Normalise(batch.x0), generator)

    def TrainStep(self) -> float:
        """One optimiser step (and EMA update); returns the batch loss."""
        t = self.config.train
        generator = StepGenerator(t.seed, self.step)
        pick = torch.randint(0, len(self.train_index), (t.batch_size,), generator=generator)
        self.model.train()
        loss = self.Loss(self.model, self.train_index[pick], generator)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if t.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), t.grad_clip)
        for group in self.optimizer.param_groups:
            group["lr"] = LearningRate(self.config, self.step)
        self.optimizer.step()
        decay = min(t.ema_decay, (1 + self.step) / (10 + self.step))
        with torch.no_grad():
            for e, p in zip(self.ema.parameters(), self.model.parameters()):
                e.lerp_(p, 1 - decay)
            for e, b in zip(self.ema.buffers(), self.model.buffers()):
                e.copy_(b)
        self.step += 1
        return float(loss.detach())

    @torch.no_grad()
    def ValidationLoss(self, *, max_examples: int = 256) -> float | None:
        """The EMA model's loss on the validation split with a fixed random source."""
        index = self.validation_index[:max_examples]
        if len(index) == 0:
            return None
        self.ema.eval()
        return float(self.Loss(self.ema, index, StepGenerator(_VALIDATION_SEED, 0)))

    def Save(self) -> None:
        """Writes a checkpoint at the current step."""
        checkpoint.SaveCheckpoint(self.out_dir, config=self.config, model=self.model,
                                  ema=self.ema, optimizer=self.optimizer, step=self.step,
                                  extra={"seconds": self.seconds,
                                         "examples": len(self.examples),
                                         "train_examples": len(self.train_index),
                                         "validation_examples": len(self.validation_index),
                                         "init_from": self.init_from})

    def _Log(self, row: dict) -> None:
        # Opened at the first row: a call with nothing left to train writes no log.
        if self._log is None:
            self._log = CsvLog(self.out_dir / LOG_NAME, LOG_FIELDS)
        self._log.Append(row)

    def Run(self, *, progress=None) -> dict:
        """Trains up to ``train.steps``, logging and checkpointing.

        Args:
            progress: optional callable taking each log row (a dict).

        Returns:
            ``{"step", "loss", "validation_loss", "seconds", "first_loss"}`` of this call.
        """
        t = self.config.train
        torch.set_num_threads(max(1, t.threads))
        self.out_dir.mkdir(parents=True, exist_ok=True)
        previous = signal.signal(signal.SIGTERM, self._OnSignal)
        losses: list[float] = []
        first = last_row = None
        try:
            while self.step < t.steps and not self._stop:
                start = time.perf_counter()
                losses.append(self.TrainStep())
                self.seconds += time.perf_counter() - start
                first = losses[0] if first is None else first
                if self.step % t.log_every == 0 or self.step == t.steps:
                    last_row = {"step": self.step, "loss": sum(losses) / len(losses),
                                "validation_loss": self.ValidationLoss(),
                                "learning_rate": LearningRate(self.config, self.step - 1),
                                "seconds": round(self.seconds, 3)}
                    self._Log(last_row)
                    losses = []
                    if progress:
                        progress(last_row)
                if self.step % t.checkpoint_every == 0:
                    self.Save()
        except KeyboardInterrupt:
            self._stop = True
        finally:
            signal.signal(signal.SIGTERM, previous)
            if first is not None:
                self.Save()
        last_row = last_row or self._LastLogRow()
        return {"step": self.step, "first_loss": first,
                "loss": None if last_row is None else last_row["loss"],
                "validation_loss": None if last_row is None else last_row["validation_loss"],
                "seconds": self.seconds, "interrupted": self._stop}

    def _LastLogRow(self) -> dict | None:
        """The last row of ``log.csv`` (numbers as floats), or None."""
        rows = ReadCsvRows(self.out_dir / LOG_NAME)
        if not rows:
            return None
        return {k: (float(v) if v not in ("", None) else None) for k, v in rows[-1].items()}

    def _OnSignal(self, signum, frame) -> None:
        self._stop = True


__all__ = ["CheckpointError", "LearningRate", "StepGenerator", "Trainer"]
