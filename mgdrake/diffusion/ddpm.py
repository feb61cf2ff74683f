"""DDPM (Ho et al. 2020) with epsilon prediction: the noise schedule, training loss, sampling.

The forward process is ``q(x_t | x_0) = N(sqrt(alpha_bar_t) x_0, (1 - alpha_bar_t) I)`` for
``t = 0 .. T-1`` (0-based: ``t = 0`` is the first noising step). The network predicts the
noise ``eps`` from ``x_t``; the loss is ``|eps - eps_theta(x_t, t)|^2``. Sampling is the
ancestral sampler with the posterior variance ``beta_tilde_t``. See ``config.ScheduleConfig``
for T and the beta schedule.

``NoiseSchedule.Respaced(k)`` samples with k < T steps (Nichol & Dhariwal 2021, "respacing"):
it keeps k evenly spaced steps s_1 < ... < s_k of the trained schedule, with the betas
1 - alpha_bar(s_i) / alpha_bar(s_{i-1}) that give the same marginals, and calls the network
with the original step numbers. With k = T it is the original schedule.
"""

import math
from collections.abc import Callable

import torch

from mgdrake.diffusion.config import DiffusionError, ScheduleConfig

# eps_theta(x_t, t) -> eps: the conditioning is bound into the callable.
NoisePredictor = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def ScheduleBetas(config: ScheduleConfig) -> torch.Tensor:
    """(T,) float64 betas of a linear or cosine schedule."""
    T = int(config.num_steps)
    if config.beta_schedule == "linear":
        return torch.linspace(config.beta_start, config.beta_end, T, dtype=torch.float64)
    if config.beta_schedule == "cosine":
        s = 0.008
        u = torch.arange(T + 1, dtype=torch.float64) / T
        f = torch.cos((u + s) / (1 + s) * math.pi / 2) ** 2
        return (1 - f[1:] / f[:-1]).clamp(max=0.999)
    raise DiffusionError(f"unknown beta schedule {config.beta_schedule!r}")


class NoiseSchedule:
    """The betas and the derived products of a DDPM, as float64 tensors (cast when used).

    Args:
        config: T and the schedule.
        betas: explicit betas (``Respaced``); default those of ``config``.
        timesteps: the trained step number of each step (``Respaced``); default 0..T-1.
    """

    def __init__(self, config: ScheduleConfig, *, betas: torch.Tensor | None = None,
                 timesteps: torch.Tensor | None = None):
        betas = ScheduleBetas(config) if betas is None else betas
        self.config = config
        self.num_steps = len(betas)
        # The step number the network was trained with, for each step of this schedule.
        self.timesteps = torch.arange(self.num_steps) if timesteps is None else timesteps
        self.clip_x0 = float(config.clip_x0)
        self.betas = betas
        self.alphas = 1 - betas
        self.alpha_bars = torch.cumprod(self.alphas, dim=0)
        previous = torch.cat([torch.ones(1, dtype=torch.float64), self.alpha_bars[:-1]])
        self.alpha_bars_previous = previous
        # Posterior q(x_{t-1} | x_t, x_0) = N(c0 x_0 + ct x_t, beta_tilde).
        self.posterior_variance = betas * (1 - previous) / (1 - self.alpha_bars)
        self.posterior_c0 = betas * previous.sqrt() / (1 - self.alpha_bars)
        self.posterior_ct = (1 - previous) * self.alphas.sqrt() / (1 - self.alpha_bars)

    def Respaced(self, num_steps: int) -> "NoiseSchedule":
        """The schedule with ``num_steps`` evenly spaced steps (see the module docstring).

        Raises:
            DiffusionError: ``num_steps`` is not in [1, T].
        """
        if not 1 <= num_steps <= self.num_steps:
            raise DiffusionError(f"cannot respace {self.num_steps} steps to {num_steps}")
        keep = torch.linspace(0, self.num_steps - 1, num_steps).round().long().unique()
        alpha_bars = self.alpha_bars[keep]
        previous = torch.cat([torch.ones(1, dtype=torch.float64), alpha_bars[:-1]])
        return NoiseSchedule(self.config, betas=1 - alpha_bars / previous,
                             timesteps=self.timesteps[keep])

    def _At(self, values: torch.Tensor, t: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        v = values.to(like.device)[t].to(like.dtype)
        return v.reshape(-1, *([1] * (like.dim() - 1)))

    def AddNoise(self, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """x_t ~ q(x_t | x_0) for the given noise: sqrt(ab) x_0 + sqrt(1 - ab) eps.

        Args:
            x0: (B, ...) clean data.
            t: (B,) int64 steps in [0, T).
            noise: like x0, standard normal.
        """
        ab = self._At(self.alpha_bars, t, x0)
        return ab.sqrt() * x0 + (1 - ab).sqrt() * noise

    def PredictX0(self, x_t: torch.Tensor, t: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
        """x_0 implied by x_t and a predicted noise."""
        ab = self._At(self.alpha_bars, t, x_t)
        return (x_t - (1 - ab).sqrt() * eps) / ab.sqrt()


def TrainingTimesteps(batch: int, num_steps: int, generator: torch.Generator) -> torch.Tensor:
    """Antithetic timesteps ("half t" of the reference): t for half the batch, T-1-t for the rest.

    Args:
        batch: B.
        num_steps: T.
        generator: the random source.

    Returns:
        (B,) int64 steps in [0, T).
    """
    half = torch.randint(0, num_steps, ((batch + 1) // 2,), generator=generator)
    return torch.cat([half, num_steps - 1 - half])[:batch]


def EpsilonLoss(predict: NoisePredictor, schedule: NoiseSchedule, x0: torch.Tensor,
                generator: torch.Generator) -> torch.Tensor:
    """The DDPM training loss mean |eps - eps_theta(x_t, t)|^2 for one batch.

    Args:
        predict: the noise predictor with its conditioning bound.
        schedule: the noise schedule.
        x0: (B, ...) normalised clean data.
        generator: seeds t and the noise (same generator state, same loss).

    Returns:
        The scalar loss.
    """
    t = TrainingTimesteps(x0.shape[0], schedule.num_steps, generator)
    noise = torch.randn(x0.shape, generator=generator, dtype=x0.dtype)
    x_t = schedule.AddNoise(x0, t, noise)
    return (predict(x_t, t) - noise).square().mean()


@torch.no_grad()
def Sample(predict: NoisePredictor, schedule: NoiseSchedule, shape: tuple[int, ...],
           generator: torch.Generator, *, dtype: torch.dtype = torch.float32,
           start: tuple[int, torch.Tensor] | None = None) -> torch.Tensor:
    """Ancestral DDPM sampling from x_T ~ N(0, I) down to x_0.

    Args:
        predict: the noise predictor with its conditioning bound.
        schedule: the noise schedule.
        shape: (B, ...) of the samples.
        generator: the only random source (same seed, same samples).
        dtype: the sample dtype.
        start: optional ``(k, x)``: run only the last k steps, from ``x`` taken as the sample
            at step k - 1 (partial denoising, e.g. of ``AddNoise(x0, k - 1, noise)``: how
            well the model removes a known amount of noise).

    Returns:
        x_0, normalised like the training data.

    Raises:
        DiffusionError: ``start``'s k is not in [1, T] or its x does not have ``shape``.
    """
    first = schedule.num_steps
    if start is None:
        x = torch.randn(shape, generator=generator, dtype=dtype)
    else:
        first, x = int(start[0]), start[1].to(dtype)
        if not 1 <= first <= schedule.num_steps or tuple(x.shape) != tuple(shape):
            raise DiffusionError(f"start needs 1 <= k <= {schedule.num_steps} and x of shape "
                                 f"{tuple(shape)}; got k={first}, x {tuple(x.shape)}")
    for step in reversed(range(first)):
        t = torch.full((shape[0],), step, dtype=torch.long)
        model_t = torch.full((shape[0],), int(schedule.timesteps[step]), dtype=torch.long)
        x0 = schedule.PredictX0(x, t, predict(x, model_t))
        if schedule.clip_x0 > 0:
            x0 = x0.clamp(-schedule.clip_x0, schedule.clip_x0)
        mean = (schedule._At(schedule.posterior_c0, t, x) * x0
                + schedule._At(schedule.posterior_ct, t, x) * x)
        if step > 0:
            variance = schedule._At(schedule.posterior_variance, t, x)
            x = mean + variance.sqrt() * torch.randn(shape, generator=generator, dtype=dtype)
        else:
            x = mean
    return x
