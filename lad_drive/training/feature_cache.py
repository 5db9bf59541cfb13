"""Feature cache: run the frozen vision encoder once per clip and store its tokens in feature shards.

The shard and manifest format is ``lad_drive.data.feature_cache``. Finetuning on feature shards
(``data.features_dir``) skips decoding, LiDAR padding and the encoder; training refuses a cache whose encoder
weights hash (``manifest.json``) differs from the encoder it would load.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torch import nn

from lad_drive.data.feature_cache import (
    DROPPED_MEMBER_PREFIXES,
    MANIFEST_NAME,
    TOKENS_MEMBER,
    UNUSED_MEMBER_PREFIXES,
    YAW_TOKENS_MEMBER,
    write_cache_manifest,
)
from lad_drive.data.shards import ShardWriter, npy_bytes
from lad_drive.data.yaw_rotation import camera_sizes_of_shards, rotate_clip, yaw_offsets
from lad_drive.models.checkpoints import build_encoder, encoder_weights_sha256

ALL_FRAMES = 1 << 30  # a feature builder window longer than any clip
# sha256 of the sensor members a cached clip was encoded from: a later cache of the same clip reuses its tokens.
SENSORS_DIGEST_MEMBER = "sensors.sha256"


def sensors_digest(raw: dict) -> str:
    """sha256 over the names and bytes of the clip's camera and LiDAR members (what the encoder reads)."""
    h = hashlib.sha256()
    for name in sorted(k for k in raw if k.startswith(DROPPED_MEMBER_PREFIXES)):
        h.update(name.encode() + b"\0" + bytes(raw[name]))
    return h.hexdigest()


def reusable_tokens(features_dir: str | Path | None, manifest_like: dict) -> dict[tuple[str, bool], dict[str, bytes]]:
    """{(sensors digest, with yaw tokens): token members} of an earlier cache made with the same encoder weights,
    features and yaw offsets as ``manifest_like`` (the DAgger rounds re-cache the base clips); empty when there is
    none or it differs. The encoder is deterministic per clip, so reused tokens equal re-encoded ones."""
    import webdataset as wds

    from lad_drive.data.feature_cache import read_cache_manifest

    if not features_dir or not (Path(features_dir) / MANIFEST_NAME).is_file():
        return {}
    manifest = read_cache_manifest(features_dir)
    if any(manifest.get(k) != manifest_like[k] for k in ("encoder_sha256", "yaw_offsets_deg", "source")):
        return {}
    memo = {}
    for shard in manifest["shards"]:
        for raw in wds.WebDataset([str(Path(features_dir) / shard["name"])], shardshuffle=False, empty_check=False):
            if SENSORS_DIGEST_MEMBER in raw:
                memo[raw[SENSORS_DIGEST_MEMBER].decode(), YAW_TOKENS_MEMBER in raw] = {
                    k: raw[k] for k in (TOKENS_MEMBER, YAW_TOKENS_MEMBER) if k in raw}
    return memo


@torch.no_grad()
def encode_features(model: nn.Module, features: dict, pad_token_id: int) -> np.ndarray:
    """Encoder tokens [T, N, C] of one clip's features (``ClipFeatureBuilder.features``, unbatched)."""
    from lad_drive.data.collate import collate_features

    return model.encode_frames(collate_features([features], pad_token_id))[0].float().numpy()


def encode_clip_tokens(model: nn.Module, builder, clip: dict) -> np.ndarray:
    """Encoder tokens [T, N, C] of one clip, through exactly the features the model would see (C2)."""
    return encode_features(model, builder.features(clip), builder.pad_token_id)


def cache_shard(
    url: str,
    out_path: Path,
    model: nn.Module,
    builder,
    on_clip: Callable[[], None] | None = None,
    yaw_offsets_deg: Sequence[float] = (),
    focal_px: dict | None = None,
    reuse: dict[tuple[str, bool], dict[str, bytes]] | None = None,
) -> int:
    """Write the feature shard of one clip shard (atomically: temp name + rename); returns the clip count.

    ``yaw_offsets_deg`` also stores the tokens of the sensors turned by each offset of the yaw augmentation
    (``focal_px`` per view), in that order. A clip whose sensors digest (and yaw views) ``reuse`` holds
    (:func:`reusable_tokens`) takes its tokens from there instead of the encoder."""
    import webdataset as wds

    from lad_drive.data.reader import decode_clip

    with ShardWriter(out_path) as writer:
        for raw in wds.WebDataset([url], shardshuffle=False, empty_check=False):
            digest = sensors_digest(raw)
            kept = {k: v for k, v in raw.items()
                    if not k.startswith(("__", *DROPPED_MEMBER_PREFIXES, *UNUSED_MEMBER_PREFIXES))}
            kept[SENSORS_DIGEST_MEMBER] = digest.encode()
            earlier = (reuse or {}).get((digest, bool(yaw_offsets_deg)))
            if earlier:
                kept.update(earlier)
            else:
                clip = decode_clip(raw)
                tokens = encode_features(model, builder.features(clip), builder.pad_token_id)
                kept[TOKENS_MEMBER] = npy_bytes(tokens.astype(np.float16))
                if yaw_offsets_deg:
                    rotated = [encode_clip_tokens(model, builder, rotate_clip(clip, math.radians(d), focal_px))
                               for d in yaw_offsets_deg]
                    kept[YAW_TOKENS_MEMBER] = npy_bytes(np.stack(rotated).astype(np.float16))
            writer.write(raw["__key__"], kept)
            if on_clip is not None:
                on_clip()
    return writer.count


class EncoderOnly(nn.Module):
    """``encode_frames`` of the full model for a bare encoder: valid frames only, in chunks."""

    def __init__(self, encoder: nn.Module, chunk_size: int):
        super().__init__()
        self.encoder, self.chunk_size = encoder, int(chunk_size)

    @torch.no_grad()
    def encode_frames(self, features: dict[str, torch.Tensor]) -> torch.Tensor:
        from lad_drive.models.vision import encode_valid_frames

        return encode_valid_frames(self.encoder, features, self.chunk_size)


def build_feature_cache(cfg: DictConfig, out_dir: str | Path, splits: Sequence[str] = ("train", "val"),
                        progress: bool = True, reuse_from: str | Path | None = None) -> Path:
    """Encode every clip of ``data.<split>_urls`` into ``out_dir/<shard name>`` and write the manifest; clips an
    earlier cache ``reuse_from`` holds (same encoder weights, features, yaw offsets) keep its tokens."""
    from tqdm.auto import tqdm

    from lad_drive.data.datamodule import expand_shards, manifest_sample_count
    from lad_drive.data.features import ClipFeatureBuilder
    from lad_drive.models.tokenizer import build_tokenizer

    out_dir = Path(out_dir)
    encoder = build_encoder(cfg.model)
    model = EncoderOnly(encoder, int(cfg.model.vision_encoder.get("chunk_size", 64)))
    # Every frame of a clip is cached: training cuts its windows from the whole clip (data.features.train_window).
    features_cfg = OmegaConf.merge(cfg.data.features, {"max_frames": ALL_FRAMES})
    offsets = yaw_offsets(cfg.data.features)
    sizes = camera_sizes_of_shards(cfg.data.get("shards_dir")) if offsets else None
    builder = ClipFeatureBuilder(features_cfg, build_tokenizer(cfg.model.tokenizer, cfg.model.llm), train=False,
                                 camera_sizes=sizes)
    sha = encoder_weights_sha256(encoder)
    source = {"model_vision_encoder": OmegaConf.to_container(cfg.model.vision_encoder, resolve=True),
              "data_features": OmegaConf.to_container(cfg.data.features, resolve=True)}
    reuse = reusable_tokens(reuse_from, {"encoder_sha256": sha, "yaw_offsets_deg": [float(d) for d in offsets],
                                         "source": source})
    entries = []
    urls_by_split = {split: expand_shards(cfg.data.get(f"{split}_urls"), f"data.{split}_urls") for split in splits}
    total = sum(manifest_sample_count(u) or 0 for u in urls_by_split.values()) or None
    with tqdm(total=total, desc="cache-features", unit="clip", disable=not progress) as bar:
        for split, urls in urls_by_split.items():
            for url in urls:
                target = out_dir / Path(url).name
                count = cache_shard(url, target, model, builder, on_clip=lambda: bar.update(1),
                                    yaw_offsets_deg=offsets if split == "train" else (),
                                    focal_px=builder.yaw_focal_px, reuse=reuse)
                entries.append({"name": target.name, "split": split, "count": count, "source": url})
    return write_cache_manifest(out_dir, entries, sha, source, yaw_offsets_deg=offsets)
