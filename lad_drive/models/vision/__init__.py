"""Vision encoders: LMDrive's memfuser (paper) and a small CPU encoder with the same interface.

Both map one batch of frames (cameras, LiDAR, speed) to ``[F, N, C]`` tokens; :func:`build_vision_encoder` picks
one from ``model.vision_encoder.kind``.
"""

from __future__ import annotations

from lad_drive.errors import ConfigError
from lad_drive.models.vision.memfuser import LMDriveVisionEncoder
from lad_drive.models.vision.small import SmallVisionEncoder


def build_vision_encoder(cfg):
    if cfg.kind == "lmdrive":
        return LMDriveVisionEncoder(cfg)
    if cfg.kind == "small":
        return SmallVisionEncoder(cfg)
    raise ConfigError(f"model.vision_encoder.kind must be 'lmdrive' or 'small', got {cfg.kind!r}")


__all__ = ["LMDriveVisionEncoder", "SmallVisionEncoder", "build_vision_encoder"]
