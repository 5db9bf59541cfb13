"""LightningDataModule over webdataset clip shards (or feature shards from `lad-data cache-features`).

Training follows the webdataset multi-GPU recipe with the pitfalls fixed (docs/training.md):

* each rank takes a disjoint slice of the shards (``urls[rank::world]``, the same split ``split_by_node`` makes)
  and *resamples* from it, and the loader stops after a fixed ``with_epoch`` batch count, so every rank runs the
  same number of steps and DDP cannot deadlock on uneven shards;
* shards are shuffled as encoded bytes, decoded afterwards; decoding, feature building and augmentation run in
  the DataLoader workers;
* all randomness is seeded from (seed, epoch, rank, worker), and the loader is rebuilt every epoch
  (``trainer.reload_dataloaders_every_n_epochs: 1``), so a resumed run sees the same batches as an uninterrupted one.

Validation is a deterministic full pass: ``split_by_node`` + ``split_by_worker``, no shuffling, partial last batch.
"""

from __future__ import annotations

import json
import math
import random
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
import webdataset as wds
from omegaconf import DictConfig

from lad_drive.data.collate import ClipCollator
from lad_drive.data.feature_cache import CACHE_SCHEMA, read_cache_manifest
from lad_drive.data.features import ClipFeatureBuilder
from lad_drive.data.shards import MANIFEST_NAME, ShardManifest
from lad_drive.data.yaw_rotation import camera_sizes_of_shards, yaw_offsets
from lad_drive.errors import ConfigError
from lad_drive.seeding import stable_seed


def expand_shards(urls: str | Sequence[str], config_key: str) -> list[str]:
    """Brace-expand ``urls`` and check every local shard exists (a clear error names the config key)."""
    if not urls:
        raise ConfigError(f"{config_key} is empty: point it at webdataset shards (e.g. train-{{000000..000003}}.tar)")
    patterns = [urls] if isinstance(urls, str) else list(urls)
    expanded = [u for p in patterns for u in wds.shardlists.expand_urls(str(p))]
    missing = [u for u in expanded if "://" not in u and not u.startswith("pipe:") and not Path(u).is_file()]
    if missing:
        more = f" (+{len(missing) - 1} more)" if len(missing) > 1 else ""
        raise ConfigError(f"{config_key}: shard {missing[0]} not found{more}; run `make data` or fix {config_key}")
    return expanded


def check_shard_count(urls: Sequence[str], world_size: int, num_workers: int, config_key: str) -> None:
    """webdataset needs at least one shard per (rank, worker); fewer leaves a worker empty and can hang DDP."""
    needed = world_size * max(1, num_workers)
    if len(urls) < needed:
        raise ConfigError(
            f"{config_key}: {len(urls)} shard(s) for {world_size} rank(s) x {max(1, num_workers)} worker(s); need at "
            f"least {needed}: re-pack with more shards or lower data.num_workers / trainer.devices"
        )


def shards_for_rank(urls: Sequence[str], rank: int, world_size: int) -> list[str]:
    """The disjoint slice of ``urls`` that ``rank`` trains on (same rule as ``wds.split_by_node``)."""
    return list(urls)[rank::world_size]


def manifest_sample_count(urls: Sequence[str]) -> int | None:
    """Total samples in ``urls`` from the ``manifest.json`` next to them: the clip shards' :class:`ShardManifest`
    or a feature cache's manifest (None when there is none, or it does not list every shard)."""
    if not urls:
        return None
    folder = Path(urls[0]).parent
    if not (folder / MANIFEST_NAME).is_file():
        return None
    if json.loads((folder / MANIFEST_NAME).read_text()).get("schema") == CACHE_SCHEMA:
        counts = {s["name"]: int(s["count"]) for s in read_cache_manifest(folder)["shards"]}
    else:
        counts = ShardManifest.load(folder).sample_counts()
    names = [Path(u).name for u in urls]
    return sum(counts[n] for n in names) if all(n in counts for n in names) else None


def _decoder(feature_shards: bool) -> Callable[[dict], dict]:
    """Clip shards decode with the C1 reader; feature shards carry encoder tokens instead of sensors."""
    if feature_shards:
        from lad_drive.data.feature_cache import decode_feature_clip

        return decode_feature_clip
    from lad_drive.data.reader import decode_clip

    return decode_clip


class _SampleStage:
    """Pipeline stage (runs in a worker): decoded clip -> ``{"key", "features", "targets"}`` with seeded augmentation."""

    def __init__(self, builder: ClipFeatureBuilder, seed: int, epoch: int, decode: Callable[[dict], dict],
                 extra_targets: Callable[[dict, int], dict] | None = None):
        self.builder, self.seed, self.epoch, self.decode = builder, seed, epoch, decode
        self.extra_targets = extra_targets

    def __call__(self, samples: Iterator[dict]) -> Iterator[dict]:
        rank, _, worker, _ = wds.utils.pytorch_worker_info()
        gen = torch.Generator()
        gen.manual_seed(stable_seed("augment", self.seed, self.epoch, rank, worker))
        for raw in samples:
            clip = self.decode(raw)
            for start, window in self.builder.window_clips(clip, gen if self.builder.train else None):
                window = self.builder.maybe_rotate(window, gen)
                sample = self.builder.sample(window, generator=gen if self.builder.train else None)
                sample["key"] = sample["key"] or str(raw.get("__key__", ""))
                if start:  # a window that does not start the clip is a sample of its own
                    sample["key"] = f"{sample['key']}_w{start:03d}"
                if self.extra_targets is not None:
                    sample["targets"].update(self.extra_targets(window, self.builder.num_frames(window)))
                yield sample


class ClipDataModule(pl.LightningDataModule):
    """Train / val loaders of collated clip batches (contract C2) for a data config and the model's tokenizer."""

    def __init__(self, data_cfg: DictConfig, tokenizer: Any, seed: int = 0,
                 decode: Callable[[dict], dict] | None = None,
                 extra_targets: Callable[[dict, int], dict] | None = None):
        """``extra_targets(clip, num_frames)`` adds task-specific targets (e.g. encoder pretraining's BEV grid)."""
        super().__init__()
        self.extra_targets = extra_targets
        self.cfg = data_cfg
        self.tokenizer = tokenizer
        self.seed = int(seed)
        self._decode = decode
        self.batch_size = int(data_cfg.batch_size)
        self.num_workers = int(data_cfg.get("num_workers", 0))
        self.shuffle_buffer = int(data_cfg.get("shuffle_buffer", 100))
        rotates_images = bool(yaw_offsets(data_cfg.features)) and not data_cfg.get("features_dir")
        camera_sizes = camera_sizes_of_shards(data_cfg.get("shards_dir")) if rotates_images else None
        self.train_builder = ClipFeatureBuilder(data_cfg.features, tokenizer, train=True, camera_sizes=camera_sizes)
        self.val_builder = ClipFeatureBuilder(data_cfg.features, tokenizer, train=False)
        self.collate = ClipCollator(self.val_builder.pad_token_id)
        self.rank, self.world_size = 0, 1
        self.train_urls: list[str] = []
        self.val_urls: list[str] = []

    @property
    def decode(self) -> Callable[[dict], dict]:
        return self._decode or _decoder(bool(self.cfg.get("features_dir")))

    def _urls_key(self, split: str) -> tuple[str, Any]:
        features_dir = self.cfg.get("features_dir")
        if features_dir:  # finetuning on cached encoder tokens
            return "data.features_dir", str(Path(features_dir) / f"{split}-*.tar")
        return f"data.{split}_urls", self.cfg.get(f"{split}_urls")

    def _resolve(self, split: str) -> list[str]:
        key, urls = self._urls_key(split)
        if isinstance(urls, str) and "*" in urls:
            found = sorted(str(p) for p in Path(urls).parent.glob(Path(urls).name))
            if not found:
                raise ConfigError(f"{key}: no {split} shards match {urls}; run `lad-data cache-features` first")
            return found
        return expand_shards(urls, key)

    def setup(self, stage: str | None = None) -> None:
        if self.trainer is not None:
            self.rank, self.world_size = int(self.trainer.global_rank), int(self.trainer.world_size)
        if stage in (None, "fit"):
            self.train_urls = self._resolve("train")
            check_shard_count(self.train_urls, self.world_size, self.num_workers, self._urls_key("train")[0])
        if stage in (None, "fit", "validate"):
            self.val_urls = self._resolve("val")
            check_shard_count(self.val_urls, self.world_size, self.num_workers, self._urls_key("val")[0])

    def batches_per_epoch(self) -> int:
        """Training batches per rank and epoch: config value, else one pass over the manifest's sample count."""
        configured = self.cfg.get("train_batches_per_epoch")
        if configured:
            return int(configured)
        total = manifest_sample_count(self.train_urls)
        if total is None:
            raise ConfigError("data.train_batches_per_epoch is null and no manifest.json gives the sample count")
        return max(1, math.ceil(total / (self.batch_size * self.world_size)))

    def _current_epoch(self) -> int:
        return int(self.trainer.current_epoch) if self.trainer is not None else 0

    def train_dataloader(self, epoch: int | None = None) -> wds.WebLoader:
        """One epoch of training batches; ``epoch`` (default: the trainer's) seeds shards, shuffle and windows."""
        if not self.train_urls:
            self.setup("fit")
        epoch = self._current_epoch() if epoch is None else int(epoch)
        shards = shards_for_rank(self.train_urls, self.rank, self.world_size)
        shuffle_seed = stable_seed("shuffle", self.seed, epoch, self.rank)
        pipeline = wds.DataPipeline(
            wds.ResampledShards(shards, seed=stable_seed("shards", self.seed, epoch), deterministic=True),
            wds.tarfile_to_samples(),
            wds.shuffle(self.shuffle_buffer, initial=min(self.shuffle_buffer, 10), rng=random.Random(shuffle_seed)),
            _SampleStage(self.train_builder, self.seed, epoch, self.decode, self.extra_targets),
            wds.batched(self.batch_size, collation_fn=self.collate, partial=False),
        )
        n = self.batches_per_epoch()
        loader = wds.WebLoader(pipeline, batch_size=None, num_workers=self.num_workers,
                               persistent_workers=False, pin_memory=False)
        return loader.with_epoch(n).with_length(n, silent=True)

    def val_dataloader(self) -> wds.WebLoader:
        if not self.val_urls:
            self.setup("validate")
        dataset = wds.WebDataset(
            self.val_urls, shardshuffle=False, nodesplitter=wds.split_by_node, workersplitter=wds.split_by_worker,
            empty_check=False,
        )
        pipeline = dataset.compose(_SampleStage(self.val_builder, self.seed, 0, self.decode, self.extra_targets)).batched(
            self.batch_size, collation_fn=self.collate, partial=True
        )
        return wds.WebLoader(pipeline, batch_size=None, num_workers=self.num_workers)
