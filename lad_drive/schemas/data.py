"""The typed shape of a dataset config (``conf/data/``): every key with its type, no values.

``conf/data/*.yaml`` extend :class:`DataConfig` (stored as ``data/schema``, lad_drive/schemas/__init__.py), so
``data.batch_size=four`` or a misspelt key in a user's dataset file fails when the config is composed, naming the
key, instead of inside a data-loader worker an hour later. The ``pack`` and
``anchors`` sections are the data tools' own configs, typed where those tools read them
(``data_tools/pack_schema.py``; ``lad-data anchors``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from omegaconf import MISSING


@dataclass
class Generate:
    """How the pipeline's ``data`` stage builds the embedded dataset (null for a dataset that is given)."""

    num_routes: int = MISSING
    seed: int = MISSING
    workers: int = MISSING
    synth_suite: str | None = MISSING
    synth_set: dict[str, Any] = field(default_factory=dict)  # conf/sim overrides for `lad-data synth --set`
    testgen_image_size: list[int] = MISSING  # [W, H]
    testgen_lidar_points: int = MISSING


@dataclass
class Yaw:
    probability: float = MISSING
    offsets_deg: list[float] = MISSING
    camera_fov_deg: float = MISSING


@dataclass
class Augment:
    enabled: bool = MISSING
    scale_jitter: list[float] = MISSING
    yaw: Yaw = field(default_factory=Yaw)


@dataclass
class Features:
    cameras: list[str] = MISSING
    image_sizes: dict[str, list[int]] | None = MISSING  # null: the pack-time sizes
    use_lidar: bool = MISSING
    lidar_max_points: int = MISSING
    max_instruction_tokens: int = MISSING
    max_frames: int = MISSING
    train_window: str = MISSING  # random_end | head
    eval_window: str = MISSING  # chunks | head
    seed: int = MISSING
    augment: Augment = field(default_factory=Augment)


@dataclass
class DataConfig:
    name: str = MISSING
    source: str = MISSING  # synth | testgen | lmdrive
    source_dir: str | None = MISSING  # null: paths.dataset_root not set (a dataset packed elsewhere)
    shards_dir: str = MISSING
    anchors_dir: str = MISSING
    train_urls: Any = MISSING  # a brace pattern or a list of shard paths
    val_urls: Any = MISSING
    features_dir: str | None = MISSING
    batch_size: int = MISSING
    num_workers: int = MISSING
    shuffle_buffer: int = MISSING
    train_batches_per_epoch: int | None = MISSING
    max_frames: int = MISSING
    generate: Generate | None = MISSING
    pack: dict[str, Any] = field(default_factory=dict)  # typed by data_tools/pack_schema.py where it packs
    pack_workers: int = MISSING
    anchors: dict[str, Any] = field(default_factory=dict)  # conf/anchors, read by `lad-data anchors`
    features: Features = field(default_factory=Features)
