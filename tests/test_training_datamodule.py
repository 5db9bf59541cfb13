"""The webdataset data module: fixed-length resampled training epochs, deterministic full-pass validation,
disjoint shards per rank, seeded (resumable) randomness and clear errors for unusable shard sets.

Shards are written here in the clip-shard member layout of docs/data.md (``meta.json``, per-clip ``*.npy``,
per-frame ``rgb_<view>_<iii>.jpg`` / ``lidar_<iii>.npy`` / ``actors_<iii>.npy``) from hand-built C1 clips.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import webdataset as wds
from omegaconf import OmegaConf
from test_training_features import VIEWS, feature_cfg, make_clip, word_tokenizer

from lad_drive.data.datamodule import ClipDataModule, check_shard_count, manifest_sample_count, shards_for_rank
from lad_drive.data.reader import PER_CLIP_ARRAYS, decode_clip
from lad_drive.data.shards import MANIFEST_NAME, ShardManifest
from lad_drive.errors import ConfigError


def _npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(a), allow_pickle=False)
    return buf.getvalue()


def clip_members(clip: dict) -> dict:
    """A C1 clip -> the shard members `lad-data pack` writes (the inverse of ``decode_clip``)."""
    t = len(clip["speed"])
    meta = {k: clip[k] for k in ("route", "town", "weather", "frame_ids", "instruction", "instruction_id", "notice")}
    meta.update(num_frames=t, split="train")
    members = {"__key__": clip["key"], "meta.json": json.dumps(meta).encode()}
    for name in PER_CLIP_ARRAYS:
        members[f"{name}.npy"] = _npy(np.asarray(clip[name]))
    for i in range(t):
        for view in VIEWS:
            ok, buf = cv2.imencode(".jpg", cv2.cvtColor(clip[f"rgb_{view}"][i], cv2.COLOR_RGB2BGR))
            assert ok
            members[f"rgb_{view}_{i:03d}.jpg"] = buf.tobytes()
        members[f"lidar_{i:03d}.npy"] = _npy(clip["lidar"][i].astype(np.float16))
        members[f"actors_{i:03d}.npy"] = _npy(clip["actors"][i])
    return members


TEST_CAMERA_SIZES = {"front_resize": [43, 32], "front_crop": 32, "side_resize": [21, 16], "side_crop": 16,
                     "center_fraction": 0.16, "center_size": 16}


def write_split(folder: Path, split: str, num_shards: int, clips_per_shard: int, frames=(3, 5), seed: int = 0,
                clip_fn=None) -> list[str]:
    """``num_shards`` shards of ``clips_per_shard`` clips with alternating lengths, plus a manifest entry per shard."""
    folder.mkdir(parents=True, exist_ok=True)
    urls, entries = [], []
    for s in range(num_shards):
        path = folder / f"{split}-{s:06d}.tar"
        with wds.TarWriter(str(path)) as writer:
            for c in range(clips_per_shard):
                n = frames[(s + c) % len(frames)]
                clip = make_clip(num_frames=n, key=f"{split}_s{s}_c{c}", seed=seed + 100 * s + c)
                if clip_fn is not None:
                    clip = clip_fn(clip, s, c)
                writer.write(clip_members(clip))
        urls.append(str(path))
        entries.append({"name": path.name, "split": split, "num_samples": clips_per_shard})
    old = ShardManifest.load(folder).shards if (folder / MANIFEST_NAME).exists() else []
    # The pack-time view sizes `lad-data pack` records (make_clip: 32 px front, 16 px other views); the yaw-rotation
    # augmentation reads them for the views' focal lengths.
    ShardManifest(shards=old + entries, config={"cameras": TEST_CAMERA_SIZES}).save(folder)
    return urls


def data_cfg(folder: Path, train: int = 4, val: int = 2, **overrides):
    cfg = {
        "train_urls": str(folder / f"train-{{000000..{train - 1:06d}}}.tar"),
        "val_urls": str(folder / f"val-{{000000..{val - 1:06d}}}.tar"),
        "features_dir": None,
        "batch_size": 2,
        "num_workers": 0,
        "shuffle_buffer": 8,
        "train_batches_per_epoch": None,
        "features": OmegaConf.to_container(feature_cfg()),
    }
    cfg.update(overrides)
    return OmegaConf.create(cfg)


@pytest.fixture
def shards(tmp_path):
    write_split(tmp_path, "train", 4, 3)
    write_split(tmp_path, "val", 2, 3)
    return tmp_path


def test_members_round_trip_through_the_reader():
    clip = make_clip(num_frames=3)
    decoded = decode_clip(clip_members(clip))
    assert decoded["instruction"] == clip["instruction"] and decoded["rgb_front"].shape == clip["rgb_front"].shape
    assert np.allclose(decoded["waypoints"], clip["waypoints"])


def test_training_epoch_has_a_fixed_batch_count_and_padding_masks(shards):
    dm = ClipDataModule(data_cfg(shards), word_tokenizer(), seed=1)
    dm.setup("fit")
    assert dm.batches_per_epoch() == 6  # 12 clips in the manifest / batch 2
    batches = list(dm.train_dataloader())
    assert len(batches) == 6 == len(dm.train_dataloader())
    for b in batches:
        f = b["features"]
        assert f["rgb_front"].shape[:2] == f["frame_mask"].shape and f["frame_mask"].shape[0] == 2
        lengths = f["frame_mask"].sum(1).tolist()
        # Training windows end at a drawn frame of their 3- or 5-frame clip (tests/test_training_windows.py).
        assert all(1 <= n <= 5 for n in lengths) and f["frame_mask"].shape[1] == max(lengths)
        assert (b["targets"]["lateral_action"][~f["frame_mask"]] == -1).all()


def test_training_order_is_seeded_per_epoch(shards):
    """Same (seed, epoch) -> same batches (what makes resume exact); the next epoch differs."""
    def keys(seed, epoch):
        dm = ClipDataModule(data_cfg(shards), word_tokenizer(), seed=seed)
        dm.setup("fit")
        dm._current_epoch = lambda: epoch
        return [k for b in dm.train_dataloader() for k in b["keys"]]

    assert keys(1, 0) == keys(1, 0)
    assert keys(1, 0) != keys(1, 1)


def test_validation_is_a_deterministic_full_pass(shards):
    dm = ClipDataModule(data_cfg(shards), word_tokenizer(), seed=1)
    dm.setup("validate")
    first = [k for b in dm.val_dataloader() for k in b["keys"]]
    assert sorted(first) == sorted(f"val_s{s}_c{c}" for s in range(2) for c in range(3))  # each clip once
    assert first == [k for b in dm.val_dataloader() for k in b["keys"]]  # same order every time


def test_ranks_train_on_disjoint_shards(monkeypatch):
    urls = [f"train-{i:06d}.tar" for i in range(5)]
    parts = [shards_for_rank(urls, r, 2) for r in range(2)]
    assert set(parts[0]).isdisjoint(parts[1]) and sorted(parts[0] + parts[1]) == urls
    # The same rule as webdataset's split_by_node (which validation uses).
    for rank in range(2):
        monkeypatch.setenv("RANK", str(rank))
        monkeypatch.setenv("WORLD_SIZE", "2")
        assert [d["url"] for d in wds.split_by_node(iter([{"url": u} for u in urls]))] == parts[rank]


def test_too_few_shards_for_ranks_times_workers_is_a_clear_error():
    with pytest.raises(ConfigError, match=r"2 shard\(s\) for 2 rank\(s\) x 2 worker\(s\); need at least 4"):
        check_shard_count(["a", "b"], world_size=2, num_workers=2, config_key="data.train_urls")


def test_missing_shards_name_the_config_key(tmp_path):
    dm = ClipDataModule(data_cfg(tmp_path), word_tokenizer())
    with pytest.raises(ConfigError, match="data.train_urls: shard .*train-000000.tar not found"):
        dm.setup("fit")


def test_manifest_sample_count(shards):
    urls = sorted(str(p) for p in shards.glob("train-*.tar"))
    assert manifest_sample_count(urls) == 12
    assert manifest_sample_count(urls[:1]) == 3
