"""Clip-shard reader (contract C1): one dict per clip, everything geometric in the project ego frame.

``read_clips(urls)`` iterates shards written by ``lad-data pack``; ``decode_clip(sample)`` turns one raw
webdataset sample into the C1 dict, so a training data module can build its own webdataset pipeline
(``resampled``, ``nodesplitter=split_by_node``, shuffling) and ``.map(decode_clip)`` after the shuffle.
Member names and units are documented in docs/data.md.
"""

from __future__ import annotations

import io
import json
import tarfile
from collections.abc import Iterator, Sequence

import cv2
import numpy as np

from lad_drive.constants import CAMERA_VIEWS, NUM_WAYPOINTS

PER_CLIP_ARRAYS = {
    "waypoints": np.float32,
    "waypoint_mask": bool,
    "lateral_action": np.int64,
    "longitudinal_action": np.int64,
    "gt_command": np.int64,
    "is_junction": bool,
    "speed": np.float32,
    "yaw": np.float32,
    "yaw_rate": np.float32,
    "target_point": np.float32,
    "light_state": np.int64,
}
ACTOR_WIDTH = 7


class ClipDecodeError(ValueError):
    """A sample misses a member or has a member of the wrong shape."""


def _npy(data: bytes) -> np.ndarray:
    return np.load(io.BytesIO(data), allow_pickle=False)


def _member(sample: dict, name: str) -> bytes:
    try:
        return sample[name]
    except KeyError as exc:
        raise ClipDecodeError(f"sample {sample.get('__key__', '?')!r} has no member {name!r}") from exc


def decode_jpeg_rgb(data: bytes) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise ClipDecodeError("undecodable JPEG member")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def decode_clip(sample: dict, decode: bool = True) -> dict:
    """Raw webdataset sample ({ext: bytes}) -> the C1 clip dict.

    ``decode=False`` skips the JPEG decoding (camera entries stay lists of JPEG bytes) for fast scans of
    labels and trajectories (``lad-data anchors``/``stats``).
    """
    meta = json.loads(_member(sample, "meta.json"))
    T = int(meta["num_frames"])
    clip = {
        "key": sample.get("__key__", ""),
        "route": meta["route"],
        "town": int(meta["town"]),
        "weather": int(meta["weather"]),
        "split": meta.get("split", ""),
        "frame_ids": [int(f) for f in meta["frame_ids"]],
        "instruction": meta["instruction"],
        "instruction_id": int(meta["instruction_id"]),
        "notice": meta.get("notice"),
    }
    for name, dtype in PER_CLIP_ARRAYS.items():
        clip[name] = _npy(_member(sample, f"{name}.npy")).astype(dtype, copy=False)
        if len(clip[name]) != T:
            raise ClipDecodeError(f"{clip['key']}: {name} has {len(clip[name])} frames, meta says {T}")
    if clip["waypoints"].shape[1:] != (NUM_WAYPOINTS, 2) or clip["waypoint_mask"].shape[1:] != (NUM_WAYPOINTS,):
        raise ClipDecodeError(f"{clip['key']}: waypoints {clip['waypoints'].shape}, expected ({T}, {NUM_WAYPOINTS}, 2)")
    for view in CAMERA_VIEWS:
        frames = [_member(sample, f"rgb_{view}_{i:03d}.jpg") for i in range(T)]
        clip[f"rgb_{view}"] = np.stack([decode_jpeg_rgb(b) for b in frames]) if decode else frames
    clip["lidar"] = [_npy(_member(sample, f"lidar_{i:03d}.npy")).astype(np.float32) for i in range(T)]
    clip["actors"] = [_npy(_member(sample, f"actors_{i:03d}.npy")).astype(np.float32) for i in range(T)]
    for i in range(T):
        if clip["lidar"][i].ndim != 2 or clip["lidar"][i].shape[1] != 4:
            raise ClipDecodeError(f"{clip['key']}: lidar frame {i} has shape {clip['lidar'][i].shape}")
        if clip["actors"][i].shape[1:] != (ACTOR_WIDTH,):
            raise ClipDecodeError(f"{clip['key']}: actors frame {i} has shape {clip['actors'][i].shape}")
    graphs = []
    for i in range(T):
        raw = sample.get(f"scene_graph_{i:03d}.json", sample.get(f"scene_graph_{i:03d}.txt"))
        graphs.append(raw.decode("utf-8") if raw is not None else None)
    clip["scene_graph"] = graphs if any(g is not None for g in graphs) else None
    return clip


def iter_tar_samples(path) -> Iterator[dict]:
    """Raw samples of one local tar shard, grouped like webdataset does (key = file name up to the first dot)."""
    current, sample = None, {}
    with tarfile.open(path, "r") as tar:
        for member in tar:
            if not member.isfile():
                continue
            base = member.name.rsplit("/", 1)[-1]
            key, _, ext = base.partition(".")
            if key != current:
                if sample:
                    yield sample
                current, sample = key, {"__key__": key, "__url__": str(path)}
            sample[ext] = tar.extractfile(member).read()
    if sample:
        yield sample


def _expand(urls: str | Sequence[str]) -> list[str]:
    from braceexpand import braceexpand

    items = [urls] if isinstance(urls, str) else [str(u) for u in urls]
    return [u for item in items for u in braceexpand(item)]


def read_clips(urls: str | Sequence[str], decode: bool = True, **webdataset_kwargs) -> Iterator[dict]:
    """Yield one C1 dict per clip from shard URL(s) (brace patterns like ``train-{000000..000003}.tar`` work).

    Local shards are read in order, once, with the standard library (no torch import). Remote URLs
    (``pipe:``, ``http://``, ...) or any keyword argument (e.g. ``nodesplitter``) go through
    ``webdataset.WebDataset``.
    """
    expanded = _expand(urls)
    remote = any(u.startswith("pipe:") or "://" in u for u in expanded)
    if not webdataset_kwargs and not remote:
        for url in expanded:
            for sample in iter_tar_samples(url):
                yield decode_clip(sample, decode=decode)
        return
    import webdataset as wds

    kwargs = {"shardshuffle": False, "empty_check": False}
    kwargs.update(webdataset_kwargs)
    for sample in wds.WebDataset(expanded, **kwargs):
        yield decode_clip(sample, decode=decode)
