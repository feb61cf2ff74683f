"""Typed configuration of the diffusion pre-grasp sampler (loadable with ``yaml_load_typed``).

One ``DiffusionConfig`` describes everything a checkpoint needs to be rebuilt: the hand
representation, the point-cloud encoder, the denoiser, the noise schedule and the training
run. ``apps/train_diffusion.py`` writes it as ``config.yaml`` beside the weights, and the
sampler reads it back from there.

The noise schedule (``ScheduleConfig``) defaults to T = 100 steps with the cosine schedule of
Nichol & Dhariwal (2021). The reference (SceneDiffuser, as used by the paper) uses T = 100
with a linear beta from 1e-4 to 1e-2; with that schedule alpha_bar_T = prod(1 - beta_t) is
0.60, so x_T still carries 77 % of the signal while sampling starts from pure noise. The
cosine schedule ends at alpha_bar_T < 1e-4 with the same T. ``beta_schedule: linear`` with
``beta_start``/``beta_end`` reproduces the reference exactly for comparison.
"""

from dataclasses import dataclass, field
from pathlib import Path

from pydrake.common.yaml import yaml_dump_typed

from mgdrake.errors import MgdrakeError
from mgdrake.typed_yaml import LoadTypedYaml

REPRESENTATIONS = ("keypoints", "joints")
SCHEDULES = ("cosine", "linear")


class DiffusionError(MgdrakeError, ValueError):
    """A diffusion configuration, dataset or input is invalid."""


class CheckpointError(MgdrakeError, FileNotFoundError):
    """A diffusion checkpoint is missing, incomplete or corrupt."""


@dataclass
class EncoderConfig:
    """PointNet++ set-abstraction encoder run on each object's point cloud.

    Attributes:
        num_points: points sampled on each object's surface per training example and sample.
        num_centres: centres kept by farthest-point sampling at each level; the last level's
            centres are the object's tokens.
        radii: ball-query radius of each level [m].
        num_neighbours: points gathered in each ball.
        widths: output feature width of each level's shared MLP.
        views_per_object: fixed point subsets per object, each grouped once
            (``pointcloud.ObjectViews``).
    """

    num_points: int = 256
    num_centres: list[int] = field(default_factory=lambda: [64, 16])
    radii: list[float] = field(default_factory=lambda: [0.02, 0.04])
    num_neighbours: list[int] = field(default_factory=lambda: [16, 16])
    widths: list[int] = field(default_factory=lambda: [32, 64])
    views_per_object: int = 32


@dataclass
class DenoiserConfig:
    """Transformer denoiser: hand tokens self-attend and cross-attend to object tokens.

    Attributes:
        width: token width d_model.
        depth: number of blocks (self-attention, cross-attention, MLP).
        heads: attention heads.
        mlp_ratio: hidden width of each block's MLP, in multiples of ``width``.
        object_embedding: append a learnable embedding per object slot to each object token
            (the paper's "object embedding"; False is the "w/o Obj Embd" ablation).
        object_embedding_width: width of that embedding (the reference: 32).
        max_objects: object slots (and embeddings) the model supports.
        surface_features: give each hand keypoint token its offset to the nearest point of
            the objects' dense surface clouds (keypoints representation only; see
            ``model.SurfaceFeatures``). Off in the checkpoints trained before it existed.
    """

    width: int = 128
    depth: int = 3
    heads: int = 4
    mlp_ratio: int = 2
    object_embedding: bool = True
    object_embedding_width: int = 32
    max_objects: int = 3
    surface_features: bool = False


@dataclass
class ScheduleConfig:
    """DDPM noise schedule (see the module docstring for the choice of default).

    Attributes:
        num_steps: T, the number of diffusion steps.
        beta_schedule: ``cosine`` (Nichol & Dhariwal) or ``linear``.
        beta_start: first beta of the linear schedule.
        beta_end: last beta of the linear schedule.
        clip_x0: clamp the predicted x_0 (in normalised units) to +-this while sampling;
            0 disables.
        sampling_steps: steps of the sampler (``ddpm.NoiseSchedule.Respaced``); T samples
            with the trained schedule, fewer trade quality for speed on the CPU.
    """

    num_steps: int = 100
    beta_schedule: str = "cosine"
    beta_start: float = 1e-4
    beta_end: float = 1e-2
    clip_x0: float = 4.0
    sampling_steps: int = 50


@dataclass
class TrainConfig:
    """The training run.

    Attributes:
        steps: total optimiser steps (re-running with a larger value continues).
        batch_size: examples per step.
        learning_rate: AdamW peak learning rate (linear warm-up, then cosine to 10 %).
        warmup_steps: linear warm-up length.
        weight_decay: AdamW weight decay.
        grad_clip: gradient-norm clip (0 disables).
        ema_decay: decay of the exponential moving average of the weights (warmed up as
            min(decay, (1 + step) / (10 + step))).
        seed: seeds initialisation and every step's batch, timesteps and noise.
        checkpoint_every: steps between checkpoints.
        log_every: steps between rows of ``log.csv``.
        validation_fraction: fraction of records held out for the validation loss.
        threads: torch CPU threads.
    """

    steps: int = 20000
    batch_size: int = 64
    learning_rate: float = 5e-4
    warmup_steps: int = 200
    weight_decay: float = 0.0
    grad_clip: float = 1.0
    ema_decay: float = 0.999
    seed: int = 0
    checkpoint_every: int = 500
    log_every: int = 50
    validation_fraction: float = 0.05
    threads: int = 1


@dataclass
class DiffusionConfig:
    """Everything that defines a diffusion sampler checkpoint.

    Attributes:
        representation: ``keypoints`` (31 x 3 Cartesian keypoints, the paper's choice) or
            ``joints`` (the 31-vector: 3 translation, 6D rotation, 22 joints; the ablation).
        palm_direction_axis_H: the palm-frame axis whose horizontal projection is the "palm
            direction" of canonicalisation and control. The default +z points from the wrist
            to the fingers: it stays well defined for grasps from above, where the palm
            normal (-y) is near vertical.
        length_scale: metres per unit of the encoder's input coordinates.
        num_contacts: contacts assigned per object to each sampled pre-grasp.
        point_cloud_seed: seed of the fixed per-object surface point banks.
        point_bank_size: points in each object's bank (the encoder samples ``num_points``).
        exclude_held_out: drop the Gen-Com held-out pairs (``splits.HELD_OUT_PAIRS``) and
            the out-of-domain objects from the training data.
        encoder: point-cloud encoder.
        denoiser: denoiser network.
        schedule: noise schedule.
        train: training run.
    """

    representation: str = "keypoints"
    palm_direction_axis_H: list[float] = field(default_factory=lambda: [0.0, 0.0, 1.0])
    length_scale: float = 0.1
    num_contacts: int = 3
    point_cloud_seed: int = 0
    point_bank_size: int = 2048
    exclude_held_out: bool = True
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    denoiser: DenoiserConfig = field(default_factory=DenoiserConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def Validate(self) -> "DiffusionConfig":
        """Checks the values that would otherwise fail deep inside torch.

        Returns:
            self.

        Raises:
            DiffusionError: an invalid value, with what is allowed.
        """
        if self.representation not in REPRESENTATIONS:
            raise DiffusionError(f"representation must be one of {REPRESENTATIONS}, got "
                                 f"{self.representation!r}")
        if self.schedule.beta_schedule not in SCHEDULES:
            raise DiffusionError(f"beta_schedule must be one of {SCHEDULES}, got "
                                 f"{self.schedule.beta_schedule!r}")
        e = self.encoder
        if not len(e.num_centres) == len(e.radii) == len(e.num_neighbours) == len(e.widths):
            raise DiffusionError("encoder.num_centres, radii, num_neighbours and widths need "
                                 "one entry per level")
        if e.num_centres and max(e.num_centres) > e.num_points:
            raise DiffusionError(f"encoder.num_centres {e.num_centres} exceed num_points "
                                 f"{e.num_points}")
        if e.num_points > self.point_bank_size:
            raise DiffusionError(f"encoder.num_points {e.num_points} exceeds point_bank_size "
                                 f"{self.point_bank_size}")
        if self.denoiser.width % self.denoiser.heads:
            raise DiffusionError(f"denoiser.width {self.denoiser.width} must be a multiple of "
                                 f"heads {self.denoiser.heads}")
        if len(self.palm_direction_axis_H) != 3:
            raise DiffusionError("palm_direction_axis_H must be a 3-vector")
        if self.denoiser.surface_features and self.representation != "keypoints":
            raise DiffusionError("denoiser.surface_features needs the keypoints representation")
        if self.schedule.num_steps < 2:
            raise DiffusionError("schedule.num_steps must be at least 2")
        return self

    def to_yaml(self) -> str:
        """The configuration as YAML."""
        return yaml_dump_typed(self)

    @staticmethod
    def from_yaml(text: str) -> "DiffusionConfig":
        """Parses and validates a configuration.

        Raises:
            DiffusionError: the YAML does not match the schema.
        """
        return LoadTypedYaml(DiffusionConfig, text, error=DiffusionError,
                             what="diffusion config").Validate()

    @staticmethod
    def Load(path: Path) -> "DiffusionConfig":
        """Reads a ``config.yaml``.

        Raises:
            CheckpointError: the file does not exist.
            DiffusionError: it is not a valid configuration.
        """
        path = Path(path)
        if not path.is_file():
            raise CheckpointError(f"no diffusion config at {path}")
        return DiffusionConfig.from_yaml(path.read_text())
