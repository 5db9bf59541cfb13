"""HeadingHead: how far the car is turned from the heading the expert drove, read from the frame's vision tokens.

Why (not in the paper; docs/model.md, "Heading correction"): at CPU scale the random-initialised Q-Former and LLM
lose the scene — their output does not move when the sensors turn by 8°, although a linear probe reads the turn from
the frozen encoder tokens at 0.98 (docs/results.md §9) — so a car that drifts a few degrees keeps drawing "straight
ahead" in its own frame. The yaw-rotation augmentation (lad_drive.data.yaw_rotation) gives every rotated training
window its exact angle δ. This head learns δ from the tokens alone, the decoder is trained on the expert's path in the
expert's heading (the targets turned back by δ), and at inference the decoded trajectory is turned by the predicted
δ̂. The two never compete: the head can only say "you are turned by δ̂", never "this road turns here", and the
manoeuvre stays p̂'s.
"""

from __future__ import annotations

import math

import torch
from torch import nn


class TokenReadout(nn.Module):
    """A small head on the frame's frozen vision tokens [F, N, C]: each (token, channel) standardised by the running
    statistics of the training frames (they vary by a few per cent of their size, docs/results.md §8; the statistics
    travel in the checkpoint), then Linear(N·C, hidden) → GELU → Linear(hidden, outputs). The heading and the
    drivable-area head are both one."""

    def __init__(self, what: str, cfg, num_tokens: int, vision_dim: int, outputs: int):
        super().__init__()
        if num_tokens <= 0:
            raise ValueError(f"{what} needs the vision encoder's token count")
        width = int(num_tokens) * int(vision_dim)
        self.standardiser = RunningStandardiser(width, float(cfg.standardise_eps))
        self.mlp = nn.Sequential(nn.Linear(width, int(cfg.hidden_dim)), nn.GELU(),
                                 nn.Linear(int(cfg.hidden_dim), int(outputs)))

    def readout(self, tokens: torch.Tensor) -> torch.Tensor:
        """[F, outputs] of every frame's tokens [F, N, C], in float32."""
        return self.mlp(self.standardiser(tokens.float().flatten(1)))


class HeadingHead(TokenReadout):
    """[F, N, C] vision tokens → δ̂ [F] in radians (counter-clockwise positive: the car turned left of the expert)."""

    def __init__(self, cfg, num_tokens: int, vision_dim: int):
        super().__init__("model.heading_head", cfg, num_tokens, vision_dim, outputs=1)
        self.scale = math.radians(float(cfg.scale_deg))  # the regression target is δ / scale (order 1)
        self.max_correction = math.radians(float(cfg.max_correction_deg))

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        """Unclamped δ̂ [F] (radians) of every frame's tokens [F, N, C]."""
        return self.readout(tokens)[:, 0] * self.scale

    def correction(self, tokens: torch.Tensor) -> torch.Tensor:
        """The turn applied to decoded trajectories: δ̂ [F] clamped to ±``max_correction_deg`` (the head has seen
        only the augmentation's angles; beyond them it extrapolates)."""
        return self(tokens).clamp(-self.max_correction, self.max_correction)

    def loss(self, tokens: torch.Tensor, offset: torch.Tensor) -> torch.Tensor:
        """Smooth-L1 of δ̂ / scale against the window's true rotation δ / scale [F] (0 for unrotated windows)."""
        return nn.functional.smooth_l1_loss(self(tokens) / self.scale, offset.float() / self.scale)


class RunningStandardiser(nn.Module):
    """Per-feature standardisation by the running mean and variance of every training row seen so far, in training
    as at inference.

    Not BatchNorm: a training batch is a few clips of correlated frames, and a window is rotated as a whole, so
    batch statistics would subtract part of the very rotation the head must read, and normalise differently in
    training than at inference. The encoder is frozen, so its tokens' distribution does not drift and the
    cumulative statistics (Chan et al.'s parallel update) converge to the training set's."""

    def __init__(self, width: int, eps: float):
        super().__init__()
        self.eps = eps
        self.register_buffer("mean", torch.zeros(width))
        self.register_buffer("var", torch.ones(width))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.training:
            with torch.no_grad():
                self._update(*self._batch_statistics(x))
        return (x - self.mean) / torch.sqrt(self.var + self.eps)

    def _batch_statistics(self, x: torch.Tensor) -> tuple[float, torch.Tensor, torch.Tensor]:
        """(rows, mean, variance) of this step's rows — over every rank under DDP, so that all replicas keep the
        same statistics (each rank would otherwise standardise by its own shard's, as plain BatchNorm does)."""
        world = torch.distributed.get_world_size() if torch.distributed.is_available() and \
            torch.distributed.is_initialized() else 1
        if world == 1:
            return float(x.shape[0]), x.mean(0), x.var(0, unbiased=False)
        rows = x.double()
        packed = torch.cat([rows.new_tensor([float(x.shape[0])]), rows.sum(0), rows.square().sum(0)])
        torch.distributed.all_reduce(packed)  # every rank calls it, with or without rows of its own
        n, width = float(packed[0]), x.shape[1]
        mean = packed[1 : width + 1] / max(n, 1.0)
        var = (packed[width + 1 :] / max(n, 1.0) - mean.square()).clamp(min=0.0)
        return n, mean.to(x.dtype), var.to(x.dtype)

    def _update(self, n: float, batch_mean: torch.Tensor, batch_var: torch.Tensor) -> None:
        """Chan et al.'s parallel update of the running mean and variance with a batch of ``n`` rows."""
        if n == 0:
            return
        seen = float(self.count)
        total = seen + n
        delta = batch_mean - self.mean
        self.var.copy_((self.var * seen + batch_var * n + delta.square() * seen * n / total) / total)
        self.mean.add_(delta * (n / total))
        self.count.fill_(total)


def turn_points(points: torch.Tensor, delta: torch.Tensor) -> torch.Tensor:
    """Points [F, ..., 2] (x forward, y left) seen from a car turned left by ``delta`` [F] radians: R(−δ)·p per row,
    the torch twin of lad_drive.data.yaw_rotation.rotate_xy."""
    shape = (delta.shape[0],) + (1,) * (points.dim() - 2)
    c, s = torch.cos(delta).view(shape).to(points), torch.sin(delta).view(shape).to(points)
    x, y = points[..., 0], points[..., 1]
    return torch.stack([c * x + s * y, -s * x + c * y], dim=-1)
