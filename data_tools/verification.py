"""``lad-data verify``: a shard set is exactly what its manifest says, and every sample decodes (contract C1).

Checks: every manifest shard exists; sha256 and sample count match; no stray shards; every sample decodes
through ``lad_drive.data.reader.decode_clip`` with consistent frame counts, shapes, value ranges and finite
geometry; optionally enough shards per split for ``world_size x num_workers`` readers.
"""

from __future__ import annotations

import json
import tarfile
from pathlib import Path

import numpy as np

from lad_drive.constants import CAMERA_VIEWS, NUM_LATERAL_ACTIONS, NUM_LONGITUDINAL_ACTIONS
from lad_drive.data.shards import ShardManifest
from lad_drive.fingerprints import sha256_file


def check_clip(clip: dict) -> list[str]:
    """Semantic checks of one decoded clip; returns problems (empty = fine)."""
    problems = []
    key = clip["key"]
    T = len(clip["frame_ids"])
    if T == 0:
        return [f"{key}: no frames"]
    if not np.isfinite(clip["waypoints"]).all() or not np.isfinite(clip["target_point"]).all():
        problems.append(f"{key}: non-finite waypoints/target_point")
    if not np.isfinite(clip["speed"]).all() or not np.isfinite(clip["yaw"]).all():
        problems.append(f"{key}: non-finite speed/yaw")
    lat, lon = clip["lateral_action"], clip["longitudinal_action"]
    if ((lat < -1) | (lat >= NUM_LATERAL_ACTIONS)).any():
        problems.append(f"{key}: lateral_action outside -1..{NUM_LATERAL_ACTIONS - 1}")
    if ((lon < -1) | (lon >= NUM_LONGITUDINAL_ACTIONS)).any():
        problems.append(f"{key}: longitudinal_action outside -1..{NUM_LONGITUDINAL_ACTIONS - 1}")
    if ((clip["light_state"] < -1) | (clip["light_state"] > 2)).any():
        problems.append(f"{key}: light_state outside -1..2")
    for view in CAMERA_VIEWS:
        images = clip[f"rgb_{view}"]
        if not isinstance(images, np.ndarray) or images.ndim != 4 or images.shape[0] != T or images.shape[3] != 3:
            problems.append(f"{key}: rgb_{view} has shape {getattr(images, 'shape', None)}, expected ({T}, H, W, 3)")
    if len(clip["lidar"]) != T or len(clip["actors"]) != T:
        problems.append(f"{key}: lidar/actors frame count differs from {T}")
    if len(clip["frame_ids"]) > 1 and (np.diff(clip["frame_ids"]) <= 0).any():
        problems.append(f"{key}: frame_ids not increasing")
    return problems


def verify_shards(directory, min_shards: int | None = None, decode: bool = True) -> dict:
    """Verify ``directory`` (with manifest.json). Returns ``{"ok", "problems", "shards", "samples"}``."""
    from lad_drive.data.reader import ClipDecodeError, decode_clip, iter_tar_samples

    d = Path(directory)
    manifest = ShardManifest.load(d)
    problems: list[str] = []
    listed = set(manifest.shard_names())
    for stray in sorted(p.name for p in d.glob("*.tar") if p.name not in listed):
        problems.append(f"{stray}: shard not listed in the manifest")
    total = 0
    for entry in manifest.shards:
        path = d / entry["name"]
        if not path.is_file():
            problems.append(f"{entry['name']}: missing")
            continue
        if sha256_file(path) != entry["sha256"]:
            problems.append(f"{entry['name']}: sha256 differs from the manifest")
        count = 0
        try:
            for sample in iter_tar_samples(path):
                count += 1
                try:
                    clip = decode_clip(sample, decode=decode)
                except (ClipDecodeError, KeyError, ValueError, json.JSONDecodeError) as exc:
                    problems.append(f"{entry['name']}/{sample['__key__']}: {exc}")
                    continue
                if decode:
                    problems.extend(f"{entry['name']}/{p}" for p in check_clip(clip))
        except (tarfile.TarError, OSError, EOFError) as exc:
            problems.append(f"{entry['name']}: unreadable tar ({exc})")
        if count != entry["num_samples"]:
            problems.append(f"{entry['name']}: {count} samples, manifest says {entry['num_samples']}")
        total += count
    if total != manifest.written_clips:
        problems.append(f"{total} samples in all shards, manifest says {manifest.written_clips}")
    if min_shards:
        for split, info in manifest.splits.items():
            if info["num_samples"] and len(info["shards"]) < min_shards:
                problems.append(f"split {split}: {len(info['shards'])} shards < {min_shards} (world_size x workers)")
    return {"ok": not problems, "problems": problems, "shards": len(manifest.shards), "samples": total}
