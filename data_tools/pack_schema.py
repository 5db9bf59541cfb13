"""The typed shape of the pack config (``conf/pack/`` with ``conf/labeling/`` under ``labeling``).

``lad-data pack`` and the pipeline's pack stage check the composed config against it before planning a single
clip, so a misspelt key or a value of the wrong type fails at once, naming the key. The sections that the packer
builds as objects (clips, cameras, labeling) are those objects' own dataclasses: one definition for both.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from data_tools.clips import ClipConfig
from data_tools.labeling import LabelingConfig
from lad_drive.data.sensors import CameraSizes


@dataclass
class Split:
    val_weathers: list[int] | None = field(default_factory=list)  # null: none
    val_towns: list[int] | None = field(default_factory=list)


@dataclass
class ShardCounts:
    train: int | None = None
    val: int | None = None


@dataclass
class Shards:
    clips_per_shard: int = 128
    num_shards: ShardCounts = field(default_factory=ShardCounts)
    shuffle_routes: bool = True


@dataclass
class Lidar:
    ego_half_extent_m: float = 1.2


@dataclass
class PackConfig:
    seed: int = 0
    label_source: str = "geometric"
    instruction_table: str | None = None
    jpeg_quality: int = 90
    multiprocessing_context: str = "spawn"
    clips: ClipConfig = field(default_factory=ClipConfig)
    split: Split = field(default_factory=Split)
    shards: Shards = field(default_factory=Shards)
    cameras: CameraSizes = field(default_factory=CameraSizes)
    lidar: Lidar = field(default_factory=Lidar)
    labeling: LabelingConfig = field(default_factory=LabelingConfig)
