"""The LiDAR scan as a bird's-eye grid on the drivable-area layout: where the rays met the ground, where they met
something standing.

Why (docs/results.md §14): the drivable-area head read the road from the encoder's 4 × 4 pooled tokens and got a
fifth of what the road map itself gives as a mode filter (+3 DS against +15, §13). The road's edges are walls the
LiDAR hits exactly, and the ground between them is where its rings land; this grid hands the head those points at
the target's own resolution (``ROAD_BEV_*``: rows = x forward, columns = y left, 1 m cells), before any pooling.
One definition for training and the agent: the feature builder makes it from a frame's cloud, the feature cache
stores it beside the tokens, and the augmentations move it like the ``road_bev`` grid it is read against.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from lad_drive.config import select
from lad_drive.constants import ROAD_BEV_CELLS, ROAD_BEV_HI, ROAD_BEV_LO
from lad_drive.data.frames import grid_cells
from lad_drive.errors import ConfigError

SCAN_BEV = "scan_bev"  # the clip / feature key, [T, SCAN_BEV_CHANNELS, ROAD_BEV_CELLS, ROAD_BEV_CELLS]
SCAN_BEV_CHANNELS = 2  # log(1 + ground returns), log(1 + returns above the ground) per cell


@dataclass(frozen=True)
class ScanBevSpec:
    """``data.features.scan_bev``: whether the builder makes the grid, and where the ground is in the clouds
    (points are in ego axes with the origin at the sensor: the ground lies ``sensor_height_m`` below it)."""

    enabled: bool = False
    sensor_height_m: float = 2.5
    obstacle_min_height_m: float = 0.2  # a return this far above the ground is something standing (kerb, wall, car)

    @classmethod
    def from_config(cls, features_cfg: Any) -> ScanBevSpec:
        node = select(features_cfg, SCAN_BEV, {}) or {}
        spec = cls(enabled=bool(select(node, "enabled", False)),
                   sensor_height_m=float(select(node, "sensor_height_m", cls.sensor_height_m)),
                   obstacle_min_height_m=float(select(node, "obstacle_min_height_m", cls.obstacle_min_height_m)))
        if spec.obstacle_min_height_m <= 0.0:
            raise ConfigError(f"data.features.scan_bev.obstacle_min_height_m must be > 0, got "
                              f"{spec.obstacle_min_height_m}")
        return spec

    def grid(self, cloud: np.ndarray) -> np.ndarray:
        """float32 [SCAN_BEV_CHANNELS, C, C] of one cloud [N, 4] (x forward, y left, z up, metres): channel 0
        counts the returns within ``obstacle_min_height_m`` of the ground, channel 1 those above, both as
        log(1 + count); points outside the grid are left out."""
        points = np.asarray(cloud, dtype=np.float64).reshape(-1, 4)  # (x, y, z, intensity), as every cloud here
        index, inside = grid_cells(points[:, :2], ROAD_BEV_LO, ROAD_BEV_HI, ROAD_BEV_CELLS)
        standing = points[:, 2] + self.sensor_height_m >= self.obstacle_min_height_m
        flat = (standing.astype(np.int64) * ROAD_BEV_CELLS + index[:, 0]) * ROAD_BEV_CELLS + index[:, 1]
        counts = np.bincount(flat[inside], minlength=SCAN_BEV_CHANNELS * ROAD_BEV_CELLS**2)
        return np.log1p(counts.reshape(SCAN_BEV_CHANNELS, ROAD_BEV_CELLS, ROAD_BEV_CELLS)).astype(np.float32)

    def grids(self, clouds) -> np.ndarray:
        """float32 [T, SCAN_BEV_CHANNELS, C, C] of a clip's clouds (a list of [N_t, 4])."""
        return np.stack([self.grid(c) for c in clouds]) if len(clouds) else \
            np.zeros((0, SCAN_BEV_CHANNELS, ROAD_BEV_CELLS, ROAD_BEV_CELLS), np.float32)
