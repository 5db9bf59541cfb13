"""A LiDAR safety brake: stop when something taller than the road's kerbs stands in the path the car is about to drive.

Why (not in the paper; docs/results.md §15): a quarter of the validation routes end with a vehicle collision,
each a 0.6 penalty on the route's score, and the model sees other cars only through its pooled tokens. The LiDAR
sees them exactly. Rule-based guards of this kind sit under the learned planner in several CARLA agents
(InterFuser's safety controller, TCP's and TransFuser's creep / brake rules); this one only ever *adds* a brake, it
never steers. The corridor follows the selected trajectory (extended straight ahead to the braking distance), so a
car in the next lane or round the bend the car is not taking does not stop it. Returns are counted only between
``min_height_m`` and ``max_height_m`` above the ground: the embedded world's kerbs and rails are 1 m walls that a
plan running along them must not stop at, vehicles are taller.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from omegaconf import OmegaConf

from lad_drive.agent.polyline import car_path, project
from lad_drive.config import merge_checked, typed
from lad_drive.errors import ConfigError
from lad_drive.schemas.agent import SafetyBrakeConfig


@dataclass
class SafetyBrake(SafetyBrakeConfig):
    """A LiDAR corridor test built from an agent section — ``agent.safety_brake`` (the brake) or
    ``agent.kerb_avoidance`` (the same test at kerb height, which picks the mode): its fields are the schema's
    (lad_drive/schemas/agent.py)."""

    @classmethod
    def from_config(cls, cfg: Any, section: str = "safety_brake") -> SafetyBrake:
        """``agent.<section>`` (``safety_brake``, or ``kerb_avoidance``: the same corridor test at kerb height) — the
        keys a mapping gives over conf/agent/default.yaml's (None: those) — checked: unknown keys, types and ranges."""
        from lad_drive.agent.config import load_agent_config

        what = f"agent.{section}"
        merged = merge_checked(what, load_agent_config()[section], OmegaConf.create(cfg or {}))
        brake = typed(cls, merged, what)
        if brake.half_width_m <= 0 or brake.min_distance_m <= 0 or brake.headway_s < 0 or brake.min_points < 1:
            raise ConfigError(f"{what}: half_width_m and min_distance_m must be > 0, headway_s >= 0, min_points >= 1")
        if not brake.min_height_m < brake.max_height_m:
            raise ConfigError(f"{what}.min_height_m must be below max_height_m")
        return brake

    def obstacle_ahead(self, cloud: np.ndarray | None, trajectory: np.ndarray, speed: float) -> bool:
        """True when at least ``min_points`` returns of ``cloud`` [N, 4] (ego axes, sensor origin) stand within
        ``half_width_m`` of the path [0, 0] → ``trajectory`` [W, 2] (ego frame, extended along its last
        direction) closer along it than the braking distance."""
        if not self.enabled or cloud is None or len(cloud) == 0:
            return False
        points = np.asarray(cloud, dtype=np.float64).reshape(-1, 4)
        height = points[:, 2] + self.sensor_height_m
        xy = points[(height >= self.min_height_m) & (height <= self.max_height_m), :2] + [self.sensor_x_m, 0.0]
        reach = self.min_distance_m + self.headway_s * max(float(speed), 0.0)
        xy = xy[np.linalg.norm(xy, axis=1) <= reach + self.half_width_m]
        if len(xy) < self.min_points:
            return False
        along, across = project(xy, _path(trajectory, reach))
        return int(np.count_nonzero((across <= self.half_width_m) & (along <= reach))) >= self.min_points


def _path(trajectory: np.ndarray, reach: float) -> np.ndarray:
    """[P, 2] polyline from the car through the waypoints, extended straight on to at least ``reach`` metres."""
    path = car_path(trajectory)
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    length = float(steps.sum())
    moving = np.flatnonzero(steps > 1e-3)
    direction = np.diff(path, axis=0)[moving[-1]] / steps[moving[-1]] if len(moving) else np.array([1.0, 0.0])
    if length < reach:
        path = np.vstack([path, path[-1] + direction * (reach - length)])
    return path
