"""Truncated diffusion on normalised trajectory anchors (diffusers' DDIMScheduler settings, "sample" prediction).

Training noises the normalised anchors at t ~ U{0, …, t_train_max}; inference starts from the anchors noised at
``t_trunc`` and makes exactly two real DDIM (η = 0) updates, t_trunc → t_trunc/2 → 0, each decoder call getting the
timestep that matches its input's noise level (``shared/reference/diffusion_decoder_reference.md`` §4).

``upstream_parity`` reproduces the released LAD-Drive forward instead: t ~ U{0, …, t_trunc − 1} in training,
timesteps [t_trunc, 0] with ``parity_scheduler_steps`` scheduler steps at inference (so the second call sees a
t = t_trunc − 1000/steps sample labelled 0), and the fixed normalisation box of the released code.
"""

from __future__ import annotations

import torch
from diffusers import DDIMScheduler
from torch import nn

from lad_drive.errors import ConfigError


class TrajectoryNormaliser(nn.Module):
    """Box [low, high] ↔ [−1, 1] per coordinate; the box comes from the anchor statistics (never clips an anchor)."""

    def __init__(self, low, high):
        super().__init__()
        self.register_buffer("low", torch.as_tensor(low, dtype=torch.float32, device="cpu"))
        self.register_buffer("high", torch.as_tensor(high, dtype=torch.float32, device="cpu"))

    def normalise(self, x: torch.Tensor) -> torch.Tensor:
        return 2 * (x - self.low) / (self.high - self.low) - 1

    def denormalise(self, x: torch.Tensor) -> torch.Tensor:
        return (x + 1) / 2 * (self.high - self.low) + self.low


class TruncatedDDIM(nn.Module):
    def __init__(self, cfg, upstream_parity: bool):
        super().__init__()
        with torch.device("cpu"):  # schedule constants stay real even when the model is built on "meta"
            self.scheduler = self._make_scheduler(cfg)
        self.t_trunc = int(cfg.t_trunc)
        self.clip_sample = bool(cfg.clip_sample)
        self.clip_range = float(cfg.clip_sample_range)
        self.upstream_parity = upstream_parity
        self.parity_scheduler_steps = int(cfg.parity_scheduler_steps)
        if self.t_trunc % 2 or not 0 < self.t_trunc < int(cfg.num_train_timesteps):
            raise ConfigError(f"model.diffusion.schedule.t_trunc must be even and in (0, T), got {self.t_trunc}")
        self.register_buffer("alphas_cumprod", self.scheduler.alphas_cumprod.clone().float(), persistent=False)
        self.final_alpha_cumprod = float(self.scheduler.final_alpha_cumprod)

    @staticmethod
    def _make_scheduler(cfg) -> DDIMScheduler:
        return DDIMScheduler(
            num_train_timesteps=int(cfg.num_train_timesteps),
            beta_start=float(cfg.beta_start),
            beta_end=float(cfg.beta_end),
            beta_schedule=str(cfg.beta_schedule),
            prediction_type="sample",
            clip_sample=bool(cfg.clip_sample),
            clip_sample_range=float(cfg.clip_sample_range),
            set_alpha_to_one=bool(cfg.set_alpha_to_one),
            steps_offset=0,
        )

    # --- training ----------------------------------------------------------------------------------------

    def sample_training_timesteps(self, n: int, device, generator: torch.Generator | None = None) -> torch.Tensor:
        high = self.t_trunc if self.upstream_parity else self.t_trunc + 1
        return torch.randint(0, high, (n,), device=device, generator=generator)

    def add_noise(self, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """q(z_t | x0) for per-row timesteps ``t`` [N] on x0 [N, ...]."""
        a = self.alphas_cumprod.to(x0.device)[t].view(-1, *([1] * (x0.dim() - 1)))
        return a.sqrt() * x0 + (1 - a).sqrt() * noise

    def clip(self, x: torch.Tensor) -> torch.Tensor:
        return x.clamp(-self.clip_range, self.clip_range) if self.clip_sample else x

    # --- inference ---------------------------------------------------------------------------------------

    def inference_timesteps(self) -> list[tuple[int, int]]:
        """(timestep of the decoder call, timestep the DDIM update lands on); −1 = the final ᾱ (returns x̂0)."""
        if self.upstream_parity:
            ratio = self.scheduler.config.num_train_timesteps // self.parity_scheduler_steps
            return [(self.t_trunc, self.t_trunc - ratio), (0, -ratio)]
        half = self.t_trunc // 2
        return [(self.t_trunc, half), (half, 0)]

    def alpha_bar(self, t: int) -> float:
        return float(self.alphas_cumprod[t]) if t >= 0 else self.final_alpha_cumprod

    def ddim_update(self, x0_pred: torch.Tensor, z: torch.Tensor, t: int, t_next: int) -> torch.Tensor:
        """Deterministic DDIM (η = 0) from z_t to z_{t_next} given the predicted (normalised) x̂0."""
        a_t, a_next = self.alpha_bar(t), self.alpha_bar(t_next)
        eps = (z - a_t**0.5 * x0_pred) / (1 - a_t) ** 0.5  # from the unclipped x̂0, as diffusers does
        return a_next**0.5 * self.clip(x0_pred) + (1 - a_next) ** 0.5 * eps
