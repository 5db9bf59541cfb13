"""Training batches decoded once and replayed from memory (encoder pretraining, ``pretrain.decoded_passes``).

Why: on a CPU, decoding every clip's JPEGs and building its features dominates an epoch of encoder pretraining
(measured on the embedded default: ~8 s of decoding against ~1 s of encoder compute per epoch at 4 frames per
clip), so the default budget was ~80 optimiser steps — after which every perception head still gave what its bias
alone gives (docs/results.md §7). Replaying decoded batches buys optimiser steps for the encoder's compute alone.

The windows a clip contributes are drawn once per decoded pass (each pass is the source's training epoch
``p``, with its own shards, shuffle and windows); every replay epoch visits all decoded batches in a new order
seeded by (seed, epoch, rank). Validation streams from the source as before (it runs once, at the end).
"""

from __future__ import annotations

from typing import Any

import lightning.pytorch as pl
import torch
from torch.utils.data import DataLoader

from lad_drive.data.datamodule import ClipDataModule
from lad_drive.errors import ConfigError
from lad_drive.seeding import stable_seed


class DecodedReplay(pl.LightningDataModule):
    """``passes`` training epochs of ``source`` decoded at setup, replayed in a seeded order every epoch."""

    def __init__(self, source: ClipDataModule, passes: int, seed: int):
        super().__init__()
        if int(passes) < 1:
            raise ConfigError(f"pretrain.decoded_passes must be >= 1 to replay (0 streams), got {passes}")
        self.source = source
        self.passes = int(passes)
        self.seed = int(seed)
        self.batches: list[dict[str, Any]] = []

    def setup(self, stage: str | None = None) -> None:
        self.source.trainer = self.trainer  # rank and world size come from the trainer, as in the source's setup
        self.source.setup(stage)
        if stage in (None, "fit") and not self.batches:
            for p in range(self.passes):
                self.batches.extend(self.source.train_dataloader(epoch=p))

    def _epoch(self) -> int:
        return int(self.trainer.current_epoch) if self.trainer is not None else 0

    def train_dataloader(self) -> DataLoader:
        rank = int(self.trainer.global_rank) if self.trainer is not None else 0
        order = torch.Generator().manual_seed(stable_seed("replay", self.seed, self._epoch(), rank))
        return DataLoader(self.batches, batch_size=None, shuffle=True, generator=order)

    def val_dataloader(self):
        return self.source.val_dataloader()
