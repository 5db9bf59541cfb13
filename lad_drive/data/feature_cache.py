"""Feature shards, the format: per clip, the clip shard's metadata and per-clip arrays (``meta.json``,
``waypoints.npy``, …) plus ``vision_tokens.npy`` (float16 [T, N, C]); camera JPEGs and LiDAR clouds are dropped.
``manifest.json`` records the sha256 of the encoder *weights*. Building the cache (running the frozen encoder) is
``lad_drive.training.feature_cache``.
"""

from __future__ import annotations

import io
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from lad_drive.data.reader import OPTIONAL_PER_CLIP_ARRAYS, PER_CLIP_ARRAYS
from lad_drive.data.yaw_rotation import YAW_TOKENS
from lad_drive.errors import ConfigError

CACHE_SCHEMA = "lad-drive-features/1"
TOKENS_MEMBER = "vision_tokens.npy"
# Tokens of the yaw-rotated sensors [K, T, N, C] (lad_drive.data.yaw_rotation), written when yaw augmentation is on.
YAW_TOKENS_MEMBER = f"{YAW_TOKENS}.npy"
MANIFEST_NAME = "manifest.json"
# Members of a clip sample that the cache replaces by the encoder tokens.
DROPPED_MEMBER_PREFIXES = ("rgb_", "lidar_")
# Members no reader of the cache uses: the per-frame actors (the encoder's pretraining targets, read from the clip
# shards). Leaving them out takes 40 of a 16-frame clip's 70 tar members, which the loader would parse every epoch.
UNUSED_MEMBER_PREFIXES = ("actors_",)


def read_cache_manifest(features_dir: str | Path) -> dict:
    path = Path(features_dir) / MANIFEST_NAME
    if not path.is_file():
        raise ConfigError(f"data.features_dir {features_dir}: no {MANIFEST_NAME}; run `lad-data cache-features` first")
    manifest = json.loads(path.read_text())
    if manifest.get("schema") != CACHE_SCHEMA:
        raise ConfigError(f"data.features_dir {features_dir} is not a feature cache (schema {manifest.get('schema')!r})")
    return manifest


def decode_feature_clip(sample: dict) -> dict:
    """Raw feature-shard sample -> a C1-shaped dict with ``vision_tokens`` instead of cameras and LiDAR."""
    meta = json.loads(sample["meta.json"])
    clip: dict[str, Any] = {
        "key": sample.get("__key__", ""),
        "route": meta.get("route", ""),
        "instruction": meta.get("instruction", ""),
        "instruction_id": int(meta.get("instruction_id", -1)),
        "frame_ids": list(meta.get("frame_ids", [])),
    }
    dtypes = {**PER_CLIP_ARRAYS, **{name: dtype for name, (dtype, _) in OPTIONAL_PER_CLIP_ARRAYS.items()}}
    for name, dtype in dtypes.items():
        member = sample.get(f"{name}.npy")
        if member is not None:
            clip[name] = np.load(io.BytesIO(member), allow_pickle=False).astype(dtype, copy=False)
    clip["vision_tokens"] = np.load(io.BytesIO(sample[TOKENS_MEMBER]), allow_pickle=False)
    if YAW_TOKENS_MEMBER in sample:
        clip[YAW_TOKENS] = np.load(io.BytesIO(sample[YAW_TOKENS_MEMBER]), allow_pickle=False)
    return clip


def write_cache_manifest(out_dir: Path, shards: Iterable[dict], encoder_sha256: str, source: dict,
                         yaw_offsets_deg: Iterable[float] = ()) -> Path:
    """The cache's manifest: its encoder, and which augmented tokens each training clip holds (``vision_tokens_yaw``:
    one per yaw offset)."""
    manifest = {
        "schema": CACHE_SCHEMA,
        "encoder_sha256": encoder_sha256,
        "yaw_offsets_deg": [float(d) for d in yaw_offsets_deg],
        "shards": list(shards),
        "source": source,
    }
    path = Path(out_dir) / MANIFEST_NAME
    path.write_text(json.dumps(manifest, indent=2))
    return path
