"""Clip-shard reader (contract C1): one dict per clip, everything geometric in the project ego frame.

``read_clips(urls)`` iterates shards written by ``lad-data pack``; ``decode_clip(sample)`` turns one raw
webdataset sample into the C1 dict, so a training data module can build its own webdataset pipeline
(``resampled``, ``nodesplitter=split_by_node``, shuffling) and ``.map(decode_clip)`` after the shuffle.
Member names and units are documented in docs/data.md.
"""

from __future__ import annotations

import io
import json
import re
import tarfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np

from lad_drive.constants import CAMERA_VIEWS, NUM_WAYPOINTS, ROAD_BEV_CELLS, ROUTE_AHEAD_M
from lad_drive.errors import DamagedShardError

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
# Arrays added after the first shards were packed: absent in older shards, read as "unknown" (NaN).
# Per-clip arrays older shards may lack: name -> (dtype, per-frame shape); a missing one reads as NaN.
OPTIONAL_PER_CLIP_ARRAYS = {"junction_distance": (np.float32, ()),
                            "route_ahead": (np.float32, (len(ROUTE_AHEAD_M), 2)),
                            # the embedded world's drivable-area grids (1 = road; LMDrive's data has none)
                            "road_bev": (np.float32, (ROAD_BEV_CELLS, ROAD_BEV_CELLS))}
ACTOR_WIDTH = 7


class ClipDecodeError(ValueError):
    """A sample misses a member or has a member of the wrong shape."""


# Prefix of the note a ClipDecodeError gets naming its shard; the message itself stays the member's problem, which
# is what `lad-data verify` prints next to the shard name.
SHARD_NOTE = "in clip shard "
# What reading a damaged shard raises: a truncated or corrupt tar (webdataset appends the shard URL to the
# exception's args) or a missing / malformed member (ClipDecodeError, noted with its shard by decode_clip).
SHARD_READ_ERRORS = (tarfile.TarError, ClipDecodeError)
# A shard URL inside an exception's text (a DataLoader worker re-raises with its traceback as the message).
_SHARD_URL = re.compile(r"[^\s'\"()<>,=]+\.tar\b")
_FIRST_ARG = re.compile(r"""\(['"](.*?)['"],""")


def _member(sample: dict, name: str) -> bytes:
    try:
        return sample[name]
    except KeyError as exc:
        raise ClipDecodeError(f"sample {sample.get('__key__', '?')!r} has no member {name!r}") from exc


def _npy(data: bytes) -> np.ndarray:
    return np.load(io.BytesIO(data), allow_pickle=False)


def _array(sample: dict, name: str) -> np.ndarray:
    """The ``.npy`` member ``name``; a missing or unreadable one is a ClipDecodeError."""
    data = _member(sample, name)
    try:
        return _npy(data)
    except (ValueError, EOFError) as exc:
        raise ClipDecodeError(f"sample {sample.get('__key__', '?')!r}: member {name!r} is not a readable .npy array "
                              f"({exc or type(exc).__name__})") from None


def decode_jpeg_rgb(data: bytes) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise ClipDecodeError("undecodable JPEG member")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def decode_clip(sample: dict, decode: bool = True) -> dict:
    """Raw webdataset sample ({ext: bytes}) -> the C1 clip dict.

    ``decode=False`` skips the JPEG decoding (camera entries stay lists of JPEG bytes) for fast scans of
    labels and trajectories (``lad-data anchors``/``stats``). A ClipDecodeError carries a note naming the shard
    (``__url__``), so a failure mid-epoch can say which file is damaged.
    """
    try:
        return _decode_members(sample, decode)
    except ClipDecodeError as exc:
        if sample.get("__url__"):
            exc.add_note(f"{SHARD_NOTE}{sample['__url__']}")
        raise


def _meta(sample: dict) -> tuple[int, dict]:
    """``(frame count, the clip's meta fields)`` from meta.json; an unreadable or incomplete one is a ClipDecodeError."""
    key = sample.get("__key__", "")
    raw = _member(sample, "meta.json")
    try:
        meta = json.loads(raw)
        num_frames = int(meta["num_frames"])
        fields = {
            "key": key,
            "route": meta["route"],
            "town": int(meta["town"]),
            "weather": int(meta["weather"]),
            "split": meta.get("split", ""),
            "frame_ids": [int(f) for f in meta["frame_ids"]],
            "instruction": meta["instruction"],
            "instruction_id": int(meta["instruction_id"]),
            "notice": meta.get("notice"),
        }
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ClipDecodeError(f"sample {key!r}: meta.json is not valid JSON ({exc})") from None
    except KeyError as exc:
        raise ClipDecodeError(f"sample {key!r}: meta.json has no {exc}") from None
    except (TypeError, ValueError) as exc:
        raise ClipDecodeError(f"sample {key!r}: meta.json has a malformed field ({exc})") from None
    return num_frames, fields


def _decode_members(sample: dict, decode: bool) -> dict:
    T, clip = _meta(sample)
    for name, dtype in PER_CLIP_ARRAYS.items():
        clip[name] = _array(sample, f"{name}.npy").astype(dtype, copy=False)
        if len(clip[name]) != T:
            raise ClipDecodeError(f"{clip['key']}: {name} has {len(clip[name])} frames, meta says {T}")
    for name, (dtype, shape) in OPTIONAL_PER_CLIP_ARRAYS.items():
        member = sample.get(f"{name}.npy")
        clip[name] = np.full((T, *shape), np.nan, dtype) if member is None else _npy(member).astype(dtype, copy=False)
    if clip["waypoints"].shape[1:] != (NUM_WAYPOINTS, 2) or clip["waypoint_mask"].shape[1:] != (NUM_WAYPOINTS,):
        raise ClipDecodeError(f"{clip['key']}: waypoints {clip['waypoints'].shape}, expected ({T}, {NUM_WAYPOINTS}, 2)")
    for view in CAMERA_VIEWS:
        frames = [_member(sample, f"rgb_{view}_{i:03d}.jpg") for i in range(T)]
        clip[f"rgb_{view}"] = np.stack([decode_jpeg_rgb(b) for b in frames]) if decode else frames
    clip["lidar"] = [_array(sample, f"lidar_{i:03d}.npy").astype(np.float32) for i in range(T)]
    clip["actors"] = [_array(sample, f"actors_{i:03d}.npy").astype(np.float32) for i in range(T)]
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


def _shard_of(exc: BaseException) -> str | None:
    """The shard a read error is about: from the exception's args or notes (in-process), else the last shard URL in
    its text (a DataLoader worker re-raises with its traceback, notes included, as the message)."""
    texts = [a for a in exc.args if isinstance(a, str)] + list(getattr(exc, "__notes__", []))
    for text in reversed(texts):
        urls = _SHARD_URL.findall(text)
        if urls:
            return urls[-1]
    return None


def _problem_of(exc: BaseException) -> str:
    """What went wrong, in one line: the exception's own message, even when a worker wrapped it in a traceback."""
    text = str(exc.args[0]) if exc.args else ""
    lines = [line.strip() for line in text.splitlines() if line.strip() and not line.strip().startswith(SHARD_NOTE)]
    problem = lines[-1] if lines else type(exc).__name__
    # A worker's last line is "module.ErrorType: message", a tar error's message the repr of webdataset's
    # (message, stream, url) args, and webdataset appends " @ <stream>" to the message.
    head, sep, rest = problem.partition(": ")
    if sep and head.rsplit(".", 1)[-1] == type(exc).__name__:
        problem = rest
    quoted = _FIRST_ARG.match(problem)
    return (quoted.group(1) if quoted else problem).split(" @ ", 1)[0]


def damaged_shard_error(exc: BaseException) -> DamagedShardError:
    """The one-line error for a shard that failed to read or decode: which shard, what is wrong, what to run."""
    shard = _shard_of(exc)
    if shard is None:
        return DamagedShardError(f"a clip shard is damaged ({_problem_of(exc)}): run `lad-data verify` on the shards "
                                 "folder and re-pack what it reports")
    return DamagedShardError(f"{shard}: damaged clip shard ({_problem_of(exc)}): run `lad-data verify "
                             f"{Path(shard).parent}` and re-pack what it reports")


@contextmanager
def damaged_shards_as_errors() -> Iterator[None]:
    """Training and evaluation stop at the first damaged shard with :func:`damaged_shard_error` (no skipping: a
    silently shrunken data set would change the results without anyone noticing)."""
    try:
        yield
    except SHARD_READ_ERRORS as exc:
        raise damaged_shard_error(exc) from None
