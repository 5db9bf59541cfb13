"""Observation (LMDrive rig, raw units) → one frame of model inputs, with the packer's own functions.

The camera crops and the LiDAR merge are ``lad_drive.data.sensors`` (what ``lad-data pack`` applies to dataset
files) and every frame conversion is ``lad_drive.data.frames``; this module only wires them to live data, so
closed-loop inputs are the training inputs by construction.
"""

from __future__ import annotations

import inspect
from typing import Any

import numpy as np

from lad_drive.config import select
from lad_drive.data import frames
from lad_drive.data.sensors import CameraSizes, merge_lidar, prepare_views
from lad_drive.errors import ConfigError

# Where a training config may record the pack-time camera sizes (conf/pack → data config → checkpoint).
CAMERA_SIZE_KEYS: tuple[str, ...] = ("data.pack.cameras", "pack.cameras", "data.cameras")
EGO_EXTENT_KEYS: tuple[str, ...] = ("data.pack.lidar.ego_half_extent_m", "pack.lidar.ego_half_extent_m")


def resolve_camera_sizes(agent_cfg: Any, checkpoint_cfg: Any = None) -> CameraSizes:
    """Pack-time camera sizes: ``agent.preprocess.cameras`` if set, else those recorded in the checkpoint."""
    explicit = select(agent_cfg, "preprocess.cameras")
    source = explicit
    if source is None and checkpoint_cfg is not None:
        source = next((v for k in CAMERA_SIZE_KEYS if (v := select(checkpoint_cfg, k)) is not None), None)
    if source is None:
        raise ConfigError(
            "the checkpoint does not record its pack-time camera sizes; set agent.preprocess.cameras "
            "(the `cameras` block of the conf/pack/*.yaml the shards were packed with)"
        )
    try:
        return CameraSizes.from_config(dict(source))
    except ValueError as exc:
        raise ConfigError(f"agent.preprocess.cameras: {exc}") from None


def resolve_ego_half_extent(agent_cfg: Any, checkpoint_cfg: Any = None) -> float:
    """Ego-point removal box of the LiDAR merge: agent config, else the checkpoint's, else the packer's default."""
    value = select(agent_cfg, "preprocess.lidar_ego_half_extent_m")
    if value is None and checkpoint_cfg is not None:
        value = next((v for k in EGO_EXTENT_KEYS if (v := select(checkpoint_cfg, k)) is not None), None)
    if value is None:
        return float(inspect.signature(merge_lidar).parameters["ego_half_extent_m"].default)
    return float(value)


class ObservationPreprocessor:
    """Turns an ``Observation`` into the per-frame dict of ``ClipFeatureBuilder.features_from_frames``.

    The Observation pairs this tick's half sweep (``lidar``) with the intermediate one before it
    (``lidar_odd``), which is exactly the packer's ``lidar[t] + lidar_odd[t-1]``.
    """

    def __init__(self, camera_sizes: CameraSizes, ego_half_extent_m: float, use_lidar: bool = True):
        self.camera_sizes = camera_sizes
        self.ego_half_extent_m = float(ego_half_extent_m)
        self.use_lidar = use_lidar

    def frame(self, obs: Any) -> dict:
        """Model-ready raw frame: pack-time crops (uint8), LiDAR in ego axes, speed, yaw, target point (ego)."""
        missing = [v for v in ("front", "left", "right", "rear") if v not in obs.cameras]
        if missing:
            raise ValueError(f"observation lacks camera view(s) {missing} (LMDrive rig: front, left, right, rear)")
        views = prepare_views(obs.cameras, self.camera_sizes)
        out: dict = {f"rgb_{view}": image for view, image in views.items()}
        if self.use_lidar:
            out["lidar"] = merge_lidar(obs.lidar, obs.lidar_odd, self.ego_half_extent_m)
        compass = float(obs.compass)
        gps = np.asarray(obs.gps, dtype=np.float64)
        out["speed"] = float(obs.speed)
        out["yaw"] = float(frames.compass_to_yaw(compass))
        out["target_point"] = frames.gps_to_ego(np.asarray(obs.target_point, dtype=np.float64), gps, compass).astype(
            np.float32
        )
        return out
