"""The lifting policy's network (a small Gaussian MLP actor-critic) and its checkpoints.

``LiftPolicy`` maps a Table I observation (``mgdrake.lifting.observations``) to a 24-D
action in [-1, 1] (sampled from a diagonal Gaussian, clipped by the caller) and a value:

- the observation vector is normalised by running mean/variance buffers (updated by PPO,
  saved with the weights);
- the student variant (no object rows) adds a PointNet feature of the scene cloud (palm
  frame): a shared per-point MLP then a max-pool;
- actor and critic are separate MLPs (tanh); the action's log standard deviation is one
  learned vector.

What the 24 action entries mean is ``systems/lift_policy.py``'s job (18 finger residuals on
the pre-grasp joints, then 6 base twist entries). A checkpoint directory holds exactly::

    DIR/config.yaml          PolicyConfig (pydrake.common.yaml.yaml_load_typed)
    DIR/policy.safetensors   the module's state dict (no pickles)

``SavePolicyCheckpoint`` / ``LoadPolicyCheckpoint`` write and read it; every problem
(missing files, corrupt YAML or tensors, weights that do not fit the config) is a
``PolicyCheckpointError``.
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from pydrake.common.yaml import yaml_dump_typed
from safetensors.torch import save

from mgdrake.errors import MgdrakeError
from mgdrake.lifting.observations import VARIANTS, ObservationLayout
from mgdrake.run_dir import AtomicWrite
from mgdrake.tensor_files import TENSOR_FILE_ERRORS, ReadTensorFile
from mgdrake.typed_yaml import LoadTypedYaml

ACTION_SIZE = 24  # 18 actuated finger targets, 6 base (or arm) joint entries
CONFIG_NAME = "config.yaml"
WEIGHTS_NAME = "policy.safetensors"
FORMAT = "mgdrake.lift_policy/1"


class PolicyCheckpointError(MgdrakeError, ValueError):
    """A lifting-policy checkpoint or configuration is missing, corrupt or mismatched."""


@dataclass
class PolicyConfig:
    """The policy network and its action mapping.

    Attributes:
        variant: "teacher" (object rows in the observation) or "student" (point cloud).
        num_objects: objects in the scene (the teacher's observation has rows for each).
        hidden_sizes: widths of the actor's and the critic's hidden layers.
        point_feature_size: student: size of the PointNet scene feature.
        num_points: student: points fed to the PointNet (strided subsample or repeat).
        init_log_std: initial log standard deviation of the Gaussian actions.
        finger_residual_rad: finger target = pre-grasp joint + this * action (per joint) [rad].
        base_linear_speed_mps: base translation target moves by this * action per second [m/s].
        base_angular_speed_radps: base (or arm) rotation targets move by this * action per
            second [rad/s].
        rate_hz: control rate of ``LiftPolicySystem`` (a periodic discrete update) [Hz].
        action_hold_s: the network acts every ``action_hold_s`` (rounded to whole control
            periods) and its action is held in between; the commands still follow the
            reference and the base rates every period. 0: a new action every period. A held
            action explores in time: a fresh Gaussian action every 20 ms is mostly filtered
            away by the fingers' PD loops (``benchmarks/RESULTS.md``, "PPO with held actions") [s].
        episode_s: how long a lift-evaluation episode runs this policy (``BuildEpisode``) [s];
            None: the controller config's squeeze_s + lift_s + hold_s (1.8 s by default, the
            PPO episode length).
        residual: False: the finger actions are residuals on the fixed pre-grasp joints and
            the base twist is integrated from the start pose. True: the policy acts as a
            residual on a reference controller (the model-based ``LiftController`` in
            ``BuildEpisode``): its finger actions are added to the reference's finger
            targets, its integrated base twist to the reference's base (or arm) targets and
            its twist to the reference's velocities (``LiftPolicySystem``'s ``reference.*``
            inputs); a zero action reproduces the reference.
    """

    variant: str = "teacher"
    num_objects: int = 2
    hidden_sizes: list[int] = field(default_factory=lambda: [256, 256])
    point_feature_size: int = 64
    num_points: int = 256
    init_log_std: float = -1.0
    finger_residual_rad: float = 0.3
    base_linear_speed_mps: float = 0.2
    base_angular_speed_radps: float = 0.5
    rate_hz: float = 50.0
    action_hold_s: float = 0.0
    episode_s: float | None = None
    residual: bool = False

    @property
    def sees_point_cloud(self) -> bool:
        """Whether the policy takes the cameras' point cloud (so needs a rendering station)."""
        return self.variant == "student"

    @property
    def hold_updates(self) -> int:
        """Control periods per network action (``action_hold_s``; at least 1)."""
        return max(1, round(self.action_hold_s * self.rate_hz))

    @property
    def observation_size(self) -> int:
        """Length of the flat Table I vector for this variant."""
        return sum(size for _, size in ObservationLayout(self.variant, self.num_objects))

    def Validate(self) -> "PolicyConfig":
        """Checks the values; returns self.

        Raises:
            PolicyCheckpointError: an unknown variant or a non-positive size or rate.
        """
        if self.variant not in VARIANTS:
            raise PolicyCheckpointError(f"unknown policy variant '{self.variant}': choose one "
                                        f"of {', '.join(VARIANTS)}")
        if self.num_objects < 1 or not self.hidden_sizes or min(self.hidden_sizes) < 1:
            raise PolicyCheckpointError("num_objects and every hidden size must be positive")
        if self.rate_hz <= 0 or (self.sees_point_cloud and (
                self.num_points < 1 or self.point_feature_size < 1)):
            raise PolicyCheckpointError("rate_hz, num_points and point_feature_size must be "
                                        "positive")
        if not self.action_hold_s >= 0:
            raise PolicyCheckpointError(f"action_hold_s must be >= 0, got {self.action_hold_s}")
        if self.episode_s is not None and self.episode_s <= 0:
            raise PolicyCheckpointError(f"episode_s must be positive or None, got "
                                        f"{self.episode_s}")
        return self

    def to_yaml(self) -> str:
        """This config as YAML."""
        return yaml_dump_typed(self)

    @staticmethod
    def from_yaml(text: str) -> "PolicyConfig":
        """Parses (and validates) a config written by ``to_yaml``."""
        return LoadTypedYaml(PolicyConfig, text, error=PolicyCheckpointError,
                             what="PolicyConfig").Validate()


def _Mlp(sizes: list[int]) -> torch.nn.Sequential:
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(torch.nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(torch.nn.Tanh())
    return torch.nn.Sequential(*layers)


class LiftPolicy(torch.nn.Module):
    """Gaussian actor-critic over Table I observations (see the module docstring).

    Args:
        config: the network's configuration.
    """

    def __init__(self, config: PolicyConfig):
        super().__init__()
        self.config = config.Validate()
        n = config.observation_size
        self.register_buffer("obs_mean", torch.zeros(n, dtype=torch.float64))
        self.register_buffer("obs_var", torch.ones(n, dtype=torch.float64))
        self.register_buffer("obs_count", torch.tensor(1e-4, dtype=torch.float64))
        feature = 0
        if config.sees_point_cloud:
            feature = config.point_feature_size
            self.point_net = _Mlp([3, 64, feature])
        self.actor = _Mlp([n + feature, *config.hidden_sizes, ACTION_SIZE])
        self.critic = _Mlp([n + feature, *config.hidden_sizes, 1])
        self.log_std = torch.nn.Parameter(torch.full((ACTION_SIZE,), config.init_log_std))
        with torch.no_grad():  # small initial actions: the policy starts near the pre-grasp
            self.actor[-1].weight.mul_(0.01)
            self.actor[-1].bias.zero_()

    def Features(self, obs: torch.Tensor, points: torch.Tensor | None = None) -> torch.Tensor:
        """Normalised observations (B, n), with the PointNet feature appended (student).

        Args:
            obs: (B, n) raw observation vectors.
            points: student: (B, num_points, 3) scene points in the palm frame [m].
        """
        z = (obs.double() - self.obs_mean) / torch.sqrt(self.obs_var + 1e-8)
        z = torch.clamp(z, -10.0, 10.0).float()
        if self.config.sees_point_cloud:
            if points is None:
                raise PolicyCheckpointError("the student policy needs the scene point cloud")
            z = torch.cat([z, self.point_net(points.float()).max(dim=1).values], dim=-1)
        return z

    def Distribution(self, obs: torch.Tensor, points: torch.Tensor | None = None):
        """(Normal over actions, value (B,)) for a batch of observations."""
        z = self.Features(obs, points)
        mean = self.actor(z)
        std = torch.exp(self.log_std).expand_as(mean)
        return torch.distributions.Normal(mean, std), self.critic(z).squeeze(-1)

    @torch.no_grad()
    def Act(self, obs: np.ndarray, points: np.ndarray | None = None, *,
            generator: torch.Generator | None = None) -> tuple[np.ndarray, float, float]:
        """(action (24,), its log-probability, value) for one observation.

        Args:
            obs: the flat observation vector.
            points: student: (num_points, 3) scene points in the palm frame.
            generator: None: the deterministic mean action; else actions are sampled with it.
        """
        distribution, value = self.Distribution(
            torch.as_tensor(obs)[None],
            None if points is None else torch.as_tensor(points)[None])
        if generator is None:
            action = distribution.mean
        else:
            action = distribution.mean + distribution.stddev * torch.randn(
                distribution.mean.shape, generator=generator)
        log_prob = distribution.log_prob(action).sum(-1)
        return action[0].numpy().astype(float), float(log_prob[0]), float(value[0])

    @torch.no_grad()
    def UpdateNormalizer(self, obs: np.ndarray) -> None:
        """Merges a batch (B, n) of raw observations into the running mean and variance."""
        batch = torch.as_tensor(obs, dtype=torch.float64)
        count = batch.shape[0]
        if count == 0:
            return
        mean, var = batch.mean(0), batch.var(0, unbiased=False)
        total = self.obs_count + count
        delta = mean - self.obs_mean
        self.obs_mean += delta * count / total
        self.obs_var.copy_((self.obs_var * self.obs_count + var * count
                            + delta ** 2 * self.obs_count * count / total) / total)
        self.obs_count.copy_(total)


def PolicyWeights(policy: LiftPolicy) -> dict[str, np.ndarray]:
    """The policy's state as numpy arrays (what rollout workers receive)."""
    return {k: v.detach().cpu().numpy().copy() for k, v in policy.state_dict().items()}


def LoadPolicyWeights(policy: LiftPolicy, weights: dict, *, where: str = "weights") -> None:
    """Loads a state dict of tensors or arrays into ``policy``.

    Raises:
        PolicyCheckpointError: the weights do not fit the policy's config.
    """
    try:
        # Arrays are copied: those from Ray's object store are read-only.
        policy.load_state_dict({k: v if isinstance(v, torch.Tensor) else
                                torch.from_numpy(np.array(v)) for k, v in weights.items()})
    except RuntimeError as e:
        raise PolicyCheckpointError(f"{where} do not fit the policy of its config "
                                    f"({policy.config.variant}, "
                                    f"{policy.config.observation_size} observations): {e}") from e


def SavePolicyCheckpoint(checkpoint_dir: Path, *, policy: LiftPolicy,
                         metadata: dict[str, str] | None = None) -> None:
    """Writes ``config.yaml`` and ``policy.safetensors`` (each replaced atomically).

    Args:
        checkpoint_dir: created if needed.
        policy: the policy to save.
        metadata: extra strings stored in the safetensors header (e.g. the PPO iteration).
    """
    checkpoint_dir = Path(checkpoint_dir)
    checkpoint_dir.mkdir(parents=True, exist_ok=True)
    AtomicWrite(checkpoint_dir / WEIGHTS_NAME,
                save({k: v.detach().contiguous().cpu() for k, v in policy.state_dict().items()},
                     metadata={"format": FORMAT, **(metadata or {})}))
    AtomicWrite(checkpoint_dir / CONFIG_NAME, policy.config.to_yaml())


def LoadPolicyCheckpoint(checkpoint_dir: Path) -> LiftPolicy:
    """The policy saved by ``SavePolicyCheckpoint``, in eval mode.

    Raises:
        PolicyCheckpointError: a file is missing or corrupt, or the weights do not fit the
            config; the message names the file and how to make a checkpoint.
    """
    checkpoint_dir = Path(checkpoint_dir)
    hint = ("train one with `.venv/bin/python apps/train_policy.py --out DIR` or pass a "
            "directory holding config.yaml and policy.safetensors")
    for name in (CONFIG_NAME, WEIGHTS_NAME):
        if not (checkpoint_dir / name).is_file():
            raise PolicyCheckpointError(f"no lifting-policy checkpoint in {checkpoint_dir}: "
                                        f"{name} is missing; {hint}")
    try:
        config = PolicyConfig.from_yaml((checkpoint_dir / CONFIG_NAME).read_text())
    except PolicyCheckpointError as e:
        raise PolicyCheckpointError(f"{checkpoint_dir / CONFIG_NAME}: {e}") from e
    path = checkpoint_dir / WEIGHTS_NAME
    try:
        weights, header = ReadTensorFile(path)
    except TENSOR_FILE_ERRORS as e:
        raise PolicyCheckpointError(f"{path} is corrupt: {e}; {hint}") from e
    if header.get("format") != FORMAT:
        raise PolicyCheckpointError(f"{path} is not a lifting-policy file (format "
                                    f"{header.get('format')!r}, expected {FORMAT!r})")
    policy = LiftPolicy(config)
    LoadPolicyWeights(policy, weights, where=f"weights in {path}")
    return policy.eval()
