"""Feature cache: run the frozen vision encoder once per clip and store its tokens in feature shards.

A feature shard holds, per clip, the clip shard's metadata and per-clip arrays (``meta.json``, ``waypoints.npy``,
…) plus ``vision_tokens.npy`` (float16 [T, N, C]); camera JPEGs and LiDAR are dropped. Finetuning on feature
shards (``data.features_dir``) skips decoding, LiDAR padding and the encoder. ``manifest.json`` records the
sha256 of the encoder *weights*, and training refuses a cache whose hash differs from the encoder it would load.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torch import nn

from lad_drive.errors import ConfigError

CACHE_SCHEMA = "lad-drive-features/1"
TOKENS_MEMBER = "vision_tokens.npy"
MANIFEST_NAME = "manifest.json"
# Members of a clip sample that the cache replaces by the encoder tokens.
DROPPED_MEMBER_PREFIXES = ("rgb_", "lidar_")
ALL_FRAMES = 1 << 30  # a feature builder window longer than any clip


def encoder_weights_sha256(encoder: nn.Module) -> str:
    """sha256 over the encoder's state dict (names, dtypes, shapes and values): identifies the weights exactly."""
    digest = hashlib.sha256()
    for name, tensor in sorted(encoder.state_dict().items()):
        t = tensor.detach().cpu().contiguous().reshape(-1)
        digest.update(f"{name}|{t.dtype}|{tuple(tensor.shape)}".encode())
        digest.update(t.view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return digest.hexdigest()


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
    from lad_drive.data.reader import OPTIONAL_PER_CLIP_ARRAYS, PER_CLIP_ARRAYS

    meta = json.loads(sample["meta.json"])
    clip: dict[str, Any] = {
        "key": sample.get("__key__", ""),
        "route": meta.get("route", ""),
        "instruction": meta.get("instruction", ""),
        "instruction_id": int(meta.get("instruction_id", -1)),
        "frame_ids": list(meta.get("frame_ids", [])),
    }
    for name, dtype in {**PER_CLIP_ARRAYS, **OPTIONAL_PER_CLIP_ARRAYS}.items():
        member = sample.get(f"{name}.npy")
        if member is not None:
            clip[name] = np.load(io.BytesIO(member), allow_pickle=False).astype(dtype, copy=False)
    clip["vision_tokens"] = np.load(io.BytesIO(sample[TOKENS_MEMBER]), allow_pickle=False)
    return clip


def _npy_bytes(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(array), allow_pickle=False)
    return buf.getvalue()


@torch.no_grad()
def encode_clip_tokens(model: nn.Module, builder, clip: dict) -> np.ndarray:
    """Encoder tokens [T, N, C] of one clip, through exactly the features the model would see (C2)."""
    from lad_drive.data.collate import collate_features

    features = collate_features([builder.features(clip)], builder.pad_token_id)
    return model.encode_frames(features)[0].float().numpy()


def cache_shard(
    url: str,
    out_path: Path,
    model: nn.Module,
    builder,
    on_clip: Callable[[], None] | None = None,
) -> int:
    """Write the feature shard of one clip shard (atomically: temp name + rename); returns the clip count."""
    import webdataset as wds

    from lad_drive.data.reader import decode_clip

    out_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_path.with_name(out_path.name + ".tmp")
    count = 0
    with wds.TarWriter(str(tmp)) as writer:
        for raw in wds.WebDataset([url], shardshuffle=False, empty_check=False):
            tokens = encode_clip_tokens(model, builder, decode_clip(raw))
            kept = {k: v for k, v in raw.items()
                    if not k.startswith("__") and not k.startswith(DROPPED_MEMBER_PREFIXES)}
            kept[TOKENS_MEMBER] = _npy_bytes(tokens.astype(np.float16))
            writer.write({"__key__": raw["__key__"], **kept})
            count += 1
            if on_clip is not None:
                on_clip()
    os.replace(tmp, out_path)
    return count


def write_cache_manifest(out_dir: Path, shards: Iterable[dict], encoder_sha256: str, source: dict) -> Path:
    manifest = {
        "schema": CACHE_SCHEMA,
        "encoder_sha256": encoder_sha256,
        "shards": list(shards),
        "source": source,
    }
    path = Path(out_dir) / MANIFEST_NAME
    path.write_text(json.dumps(manifest, indent=2))
    return path


def build_encoder(model_cfg: DictConfig) -> nn.Module:
    """The configured vision encoder with its weights (``model.vision_encoder.checkpoint``), without the LLM.

    Loads exactly as the full model does, so the weight hash matches the one training computes.
    """
    from lad_drive.models.checkpoints import LoadReport, load_into, load_lmdrive_vision_encoder, read_state_dict
    from lad_drive.models.vision import build_vision_encoder

    vcfg = model_cfg.vision_encoder
    encoder = build_vision_encoder(vcfg)
    if vcfg.get("checkpoint"):
        if vcfg.kind == "lmdrive":
            load_lmdrive_vision_encoder(encoder, vcfg.checkpoint)
        else:
            load_into(encoder, read_state_dict(vcfg.checkpoint, "state_dict"), LoadReport(), True,
                      "vision-encoder checkpoint (model.vision_encoder.checkpoint)")
    return encoder.eval()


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
                        progress: bool = True) -> Path:
    """Encode every clip of ``data.<split>_urls`` into ``out_dir/<shard name>`` and write the manifest."""
    from tqdm.auto import tqdm

    from lad_drive.data.datamodule import expand_shards, manifest_sample_count
    from lad_drive.data.features import ClipFeatureBuilder
    from lad_drive.models.tokenizer import build_tokenizer

    out_dir = Path(out_dir)
    encoder = build_encoder(cfg.model)
    model = EncoderOnly(encoder, int(cfg.model.vision_encoder.get("chunk_size", 64)))
    # Every frame of a clip is cached: training cuts its windows from the whole clip (data.features.train_window).
    features_cfg = OmegaConf.merge(cfg.data.features, {"max_frames": ALL_FRAMES})
    builder = ClipFeatureBuilder(features_cfg, build_tokenizer(cfg.model.tokenizer, cfg.model.llm), train=False)
    sha = encoder_weights_sha256(encoder)
    entries = []
    urls_by_split = {split: expand_shards(cfg.data.get(f"{split}_urls"), f"data.{split}_urls") for split in splits}
    total = sum(manifest_sample_count(u) or 0 for u in urls_by_split.values()) or None
    with tqdm(total=total, desc="cache-features", unit="clip", disable=not progress) as bar:
        for split, urls in urls_by_split.items():
            for url in urls:
                target = out_dir / Path(url).name
                count = cache_shard(url, target, model, builder, on_clip=lambda: bar.update(1))
                entries.append({"name": target.name, "split": split, "count": count, "source": url})
    source = {"model_vision_encoder": OmegaConf.to_container(cfg.model.vision_encoder, resolve=True),
              "data_features": OmegaConf.to_container(cfg.data.features, resolve=True)}
    return write_cache_manifest(out_dir, entries, sha, source)
