"""HeadingHead: how far the car is turned from the heading the expert drove, read from the frame's vision tokens.

Why (not in the paper; docs/model.md, "Heading correction"): at CPU scale the random-initialised Q-Former and LLM
lose the scene — their output does not move when the sensors turn by 8°, although a linear probe reads the turn from
the frozen encoder tokens at 0.98 (docs/results.md §9) — so a car that drifts a few degrees keeps drawing "straight
ahead" in its own frame. The yaw-rotation augmentation (lad_drive.data.yaw_rotation) gives every rotated training
window its exact angle δ. This head learns δ from the tokens alone, the decoder is trained on the expert's path in the
expert's heading (the targets turned back by δ), and at inference the decoded trajectory is turned by the predicted
δ̂. The two never compete: the head can only say "you are turned by δ̂", never "this road turns here", and the
manoeuvre stays p̂'s.

With ``lateral`` the head also reads ŝ, how far the car is beside the expert's path (learnt from the augmentation's
sideways shifts, ``augment.yaw.shifts_m``): the decoder learns the path from the expert's place, and at inference
the trajectory is moved by ŝ too — a car that drifted off the lane centre is given the way back to it.
"""

from __future__ import annotations

import math

import torch
from torch import nn


class TokenReadout(nn.Module):
    """A small head on the frame's frozen vision tokens [F, N, C]: each (token, channel) standardised by the running
    statistics of the training frames (they vary by a few per cent of their size, docs/results.md §8; the statistics
    travel in the checkpoint), then Linear(N·C, hidden) → GELU → Linear(hidden, outputs). The heading and the
    drivable-area head are both one; the drivable-area head may read the LiDAR's BEV grid beside the tokens."""

    def __init__(self, what: str, cfg, num_tokens: int, vision_dim: int, outputs: int, extra_inputs: int = 0):
        super().__init__()
        if num_tokens <= 0:
            raise ValueError(f"{what} needs the vision encoder's token count")
        width = int(num_tokens) * int(vision_dim) + int(extra_inputs)  # extra: per-frame inputs beside the tokens
        self.standardiser = RunningStandardiser(width, float(cfg.standardise_eps))
        self.mlp = nn.Sequential(nn.Linear(width, int(cfg.hidden_dim)), nn.GELU(),
                                 nn.Linear(int(cfg.hidden_dim), int(outputs)))

    def readout(self, tokens: torch.Tensor, extra: torch.Tensor | None = None) -> torch.Tensor:
        """[F, outputs] of every frame's tokens [F, N, C] (and ``extra_inputs`` more per frame, [F, ...]), in
        float32."""
        rows = tokens.float().flatten(1)
        if extra is not None:
            rows = torch.cat([rows, extra.float().flatten(1)], dim=1)
        return self.mlp(self.standardiser(rows))


class HeadingHead(TokenReadout):
    """[F, N, C] vision tokens → δ̂ [F] in radians (counter-clockwise positive: the car turned left of the expert)
    and, with ``lateral``, ŝ [F] in metres (positive: the car left of the expert's path)."""

    def __init__(self, cfg, num_tokens: int, vision_dim: int):
        lateral = bool(cfg.get("lateral", False))
        super().__init__("model.heading_head", cfg, num_tokens, vision_dim, outputs=1 + int(lateral))
        self.lateral = lateral
        self.scale = math.radians(float(cfg.scale_deg))  # the regression target is δ / scale (order 1)
        self.max_correction = math.radians(float(cfg.max_correction_deg))
        self.lateral_scale = float(cfg.get("lateral_scale_m", 1.0))  # ... and s / lateral_scale
        self.max_lateral = float(cfg.get("max_lateral_m", 2.0))

    def pose(self, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Unclamped (δ̂ [F] radians, ŝ [F] metres or None without ``lateral``) of every frame's tokens [F, N, C]."""
        out = self.readout(tokens)
        return out[:, 0] * self.scale, (out[:, 1] * self.lateral_scale if self.lateral else None)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        """Unclamped δ̂ [F] (radians) of every frame's tokens [F, N, C]."""
        return self.pose(tokens)[0]

    def correction(self, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The move applied to decoded trajectories: the turn δ̂ [F] clamped to ±``max_correction_deg`` (the head
        has seen only the augmentation's angles; beyond them it extrapolates) and, with ``lateral``, the sideways
        move ŝ [F] clamped to ±``max_lateral_m`` (else None)."""
        delta, shift = self.pose(tokens)
        delta = delta.clamp(-self.max_correction, self.max_correction)
        return delta, (None if shift is None else shift.clamp(-self.max_lateral, self.max_lateral))

    def loss(self, tokens: torch.Tensor, offset: torch.Tensor, shift: torch.Tensor | None = None) -> torch.Tensor:
        """Smooth-L1 of δ̂ / scale against the window's true rotation δ / scale [F] (0 for unrotated windows), plus
        with ``lateral`` that of ŝ / lateral_scale against its true shift (0 for unshifted windows)."""
        delta, lateral = self.pose(tokens)
        loss = nn.functional.smooth_l1_loss(delta / self.scale, offset.float() / self.scale)
        if self.lateral:
            if shift is None:
                raise ValueError("model.heading_head.lateral needs the windows' lateral shift")
            loss = loss + nn.functional.smooth_l1_loss(lateral / self.lateral_scale, shift.float() / self.lateral_scale)
        return loss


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


def move_points(points: torch.Tensor, delta: torch.Tensor, shift: torch.Tensor | None) -> torch.Tensor:
    """Points [F, ..., 2] of the expert's frame seen from a car ``shift`` [F] metres to its left and turned left by
    ``delta`` [F]: R(−δ)·(p − (0, s)), the torch twin of lad_drive.data.yaw_rotation.rotate_clip's move."""
    return turn_points(points if shift is None else points - _sideways(points, shift), delta)


def unmove_points(points: torch.Tensor, delta: torch.Tensor, shift: torch.Tensor | None) -> torch.Tensor:
    """The inverse of :func:`move_points`: points seen from the moved car back in the expert's frame."""
    points = turn_points(points, -delta)
    return points if shift is None else points + _sideways(points, shift)


def _sideways(points: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
    """(0, s) per row, shaped like ``points`` [F, ..., 2]."""
    offset = torch.zeros_like(points)
    offset[..., 1] = shift.view((shift.shape[0],) + (1,) * (points.dim() - 2)).to(points)
    return offset


def turn_points(points: torch.Tensor, delta: torch.Tensor) -> torch.Tensor:
    """Points [F, ..., 2] (x forward, y left) seen from a car turned left by ``delta`` [F] radians: R(−δ)·p per row,
    the torch twin of lad_drive.data.yaw_rotation.rotate_xy."""
    shape = (delta.shape[0],) + (1,) * (points.dim() - 2)
    c, s = torch.cos(delta).view(shape).to(points), torch.sin(delta).view(shape).to(points)
    x, y = points[..., 0], points[..., 1]
    return torch.stack([c * x + s * y, -s * x + c * y], dim=-1)
