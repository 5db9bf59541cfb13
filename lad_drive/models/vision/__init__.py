"""Vision encoders: LMDrive's memfuser (paper) and a small CPU encoder with the same interface.

Both map one batch of frames (cameras, LiDAR, speed) to ``[F, N, C]`` tokens; :func:`build_vision_encoder` picks
one from ``model.vision_encoder.kind`` (the ``model/vision_encoder`` config subgroup: small | lmdrive).
"""

from __future__ import annotations

import torch
from torch import nn

from lad_drive.errors import ConfigError
from lad_drive.models.vision.memfuser import LMDriveVisionEncoder
from lad_drive.models.vision.small import SmallVisionEncoder


def build_vision_encoder(cfg):
    if cfg.kind == "lmdrive":
        return LMDriveVisionEncoder(cfg)
    if cfg.kind == "small":
        return SmallVisionEncoder(cfg)
    raise ConfigError(f"model.vision_encoder.kind must be 'lmdrive' or 'small', got {cfg.kind!r}")


def encode_valid_frames(encoder: nn.Module, features: dict[str, torch.Tensor], chunk_size: int) -> torch.Tensor:
    """Vision tokens [B, T, N, C] of batched features (contract C2): only valid frames are encoded, ``chunk_size``
    frames at a time (bounds memory), padded frames get zeros. Shared by the model and the feature cache."""
    frame_mask = features["frame_mask"]
    batch, frames = frame_mask.shape
    valid = frame_mask.reshape(-1)
    inputs = {f"rgb_{v}": features[f"rgb_{v}"].flatten(0, 1)[valid] for v in encoder.views}
    inputs["lidar"] = features["lidar"].flatten(0, 1)[valid]
    inputs["lidar_num_points"] = features["lidar_num_points"].flatten(0, 1)[valid]
    inputs["speed"] = features["ego_status"][..., 0].flatten(0, 1)[valid]
    n_valid = int(valid.sum())
    chunks = [encoder({k: v[start : start + chunk_size] for k, v in inputs.items()})
              for start in range(0, n_valid, chunk_size)]
    n_tok, dim = encoder.num_tokens, encoder.embed_dim
    dtype = chunks[0].dtype if chunks else torch.float32
    out = frame_mask.new_zeros((batch * frames, n_tok, dim), dtype=dtype)
    if chunks:
        out[valid] = torch.cat(chunks)
    return out.view(batch, frames, n_tok, dim)


__all__ = ["LMDriveVisionEncoder", "SmallVisionEncoder", "build_vision_encoder", "encode_valid_frames"]
