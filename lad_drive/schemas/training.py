"""The typed shape of the ``pretrain`` (the encoder's perception pretraining), ``on_policy`` (DAgger rounds) and
``optim`` sections of ``conf/train.yaml``, fields of :class:`lad_drive.schemas.TrainConfig`.

``pretrain.epochs=two`` fails when the config is composed; ``+pretrain.lane_points=5`` — a target that was taken
out — fails at the config stage (:func:`lad_drive.config.check_schema_keys`) instead of being silently ignored.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from omegaconf import MISSING


@dataclass
class Bev:
    range_lo: list[float] = MISSING  # ego frame x forward, y left (m)
    range_hi: list[float] = MISSING
    cells: int = MISSING


@dataclass
class Head:
    num_heads: int = MISSING
    ffn_dim: int = MISSING
    init_std: float = MISSING


@dataclass
class LossWeights:
    occupancy: float = MISSING
    waypoints: float = MISSING
    light: float = MISSING
    junction: float = MISSING
    heading: float = MISSING


@dataclass
class Optim:
    """AdamW + linear warmup then cosine: the training's ``optim`` section and the pretraining's ``pretrain.optim``."""

    lr: float = MISSING
    init_lr: float = MISSING
    min_lr: float = MISSING
    weight_decay: float = MISSING
    betas: list[float] = MISSING
    eps: float = MISSING
    warmup_steps: int = MISSING
    warmup_fraction: float = MISSING
    fused: bool = MISSING  # torch's one-kernel AdamW (CPU and CUDA): same update, other float rounding


@dataclass
class PretrainConfig:
    output: str = MISSING
    epochs: int = MISSING
    batch_size: int = MISSING
    train_batches_per_epoch: int | None = MISSING
    frames_per_clip: int = MISSING
    decoded_passes: int = MISSING
    occupancy_pos_weight: float = MISSING
    bev: Bev = field(default_factory=Bev)
    head: Head = field(default_factory=Head)
    junction_bins_m: list[float] = MISSING
    heading_target: bool = MISSING
    heading_scale_deg: float = MISSING
    loss_weights: LossWeights = field(default_factory=LossWeights)
    optim: Optim = field(default_factory=Optim)


@dataclass
class OnPolicyConfig:
    rounds: int = MISSING
    dir: str = MISSING
    trigger_m: float = MISSING
    trigger_deg: float = MISSING
    expert_s: list[float] = MISSING
    start_after_s: float = MISSING
    search_window_m: float = MISSING
    index_offset: int = MISSING
    workers: int = MISSING
