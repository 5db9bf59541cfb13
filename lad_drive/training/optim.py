"""AdamW with decoupled weight decay on matrices only, and the paper's per-step warmup + cosine schedule.

Paper §IV: weight decay 0.1; linear warmup from 5e-7 to the peak 2e-5, then cosine decay to 1e-6. Upstream
applies the cosine per *epoch*; we step it per optimiser step so short CPU runs see a smooth schedule.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import torch
from torch import nn

from lad_drive.errors import ConfigError


def parameter_groups(model: nn.Module, weight_decay: float) -> list[dict[str, Any]]:
    """Two AdamW groups: decay for weight matrices, none for biases and 1-D parameters (norms, scales, embeddings of size 1)."""
    decay, no_decay = [], []
    for _, param in model.named_parameters():
        if not param.requires_grad:
            continue
        (decay if param.ndim >= 2 else no_decay).append(param)
    groups = []
    if decay:
        groups.append({"params": decay, "weight_decay": weight_decay})
    if no_decay:
        groups.append({"params": no_decay, "weight_decay": 0.0})
    if not groups:
        raise ConfigError("no trainable parameters: check training.freeze (everything is frozen)")
    return groups


def warmup_cosine_factor(step: int, warmup_steps: int, total_steps: int, init_lr: float, peak_lr: float,
                         min_lr: float) -> float:
    """LR at ``step`` divided by ``peak_lr``: linear init→peak over ``warmup_steps``, then cosine peak→min."""
    if peak_lr <= 0:
        raise ConfigError(f"optim.lr must be > 0, got {peak_lr}")
    if step < warmup_steps:
        lr = init_lr + (peak_lr - init_lr) * step / max(1, warmup_steps)
    else:
        span = max(1, total_steps - warmup_steps)
        progress = min(1.0, (step - warmup_steps) / span)
        lr = min_lr + (peak_lr - min_lr) * 0.5 * (1.0 + math.cos(math.pi * progress))
    return lr / peak_lr


def resolve_warmup_steps(optim_cfg: Any, total_steps: int) -> int:
    """``warmup_steps`` if set (> 0), else ``warmup_fraction`` of the run."""
    steps = int(optim_cfg.get("warmup_steps", 0) or 0)
    if steps > 0:
        return min(steps, max(1, total_steps))
    return max(1, round(float(optim_cfg.get("warmup_fraction", 0.1)) * total_steps))


def build_optimizer(params: Iterable[dict[str, Any]], optim_cfg: Any) -> torch.optim.Optimizer:
    betas = tuple(float(b) for b in optim_cfg.get("betas", (0.9, 0.999)))
    return torch.optim.AdamW(
        list(params), lr=float(optim_cfg.lr), betas=betas, eps=float(optim_cfg.get("eps", 1e-8)),
        fused=bool(optim_cfg.get("fused", False)) or None,  # None, not False: torch's own pick (foreach on CUDA)
    )


def build_scheduler(optimizer: torch.optim.Optimizer, optim_cfg: Any, total_steps: int) -> torch.optim.lr_scheduler.LambdaLR:
    warmup = resolve_warmup_steps(optim_cfg, total_steps)
    init_lr, peak, min_lr = float(optim_cfg.init_lr), float(optim_cfg.lr), float(optim_cfg.min_lr)
    if not init_lr <= peak or not min_lr <= peak:
        raise ConfigError(f"optim: need init_lr <= lr and min_lr <= lr, got {init_lr}, {peak}, {min_lr}")
    return torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda step: warmup_cosine_factor(step, warmup, total_steps, init_lr, peak, min_lr)
    )
