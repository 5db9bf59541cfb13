"""A LiDAR kerb guard: drive another of the decoder's modes when the chosen one runs the car into a road-edge wall.

Why (not in the paper; docs/results.md §17): layout collisions are the embedded closed loop's largest loss (150 of
192 validation routes), two thirds of them inside junctions on the *inside* of the turn — the car turns early and
cuts the corner — while a better plan is often among the 20 modes (§13: the mode nearest the route scores 68-87 DS
where the model's choice scores 47-50). The LiDAR sees the road-edge walls exactly; a learned road grid blurs the
very edges that matter (§14). So after the model (and its drivable-area filter) has chosen, the guard checks the
chosen plan's swept corridor — the path from the car through its waypoints, as wide as the car — against the
returns of low walls, and if the corridor is blocked it drives the highest-scoring mode whose corridor is clear
(none clear: the model's choice stands). It never brakes and never invents a path: it only re-ranks modes.

What counts as a wall: returns between ``min_height_m`` and ``max_height_m`` above the ground (the embedded kerbs,
rails and building fronts are 1 m walls; CARLA's kerbs are lower, its buildings taller) in ground cells of
``cell_m`` whose tallest return stays below ``tall_height_m`` — a vehicle's cells reach above it, and vehicles are
the safety brake's business (lad_drive/agent/safety_brake.py), not a reason to swerve.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from lad_drive.agent.safety_brake import path_through, project_onto
from lad_drive.config import typed
from lad_drive.errors import ConfigError


@dataclass(frozen=True)
class KerbGuard:
    """``agent.kerb_guard``: the corridor's half width, which returns are a wall, how many block a plan, and how
    confident a replacement mode must be relative to the chosen one."""

    enabled: bool = False
    half_width_m: float = 1.0     # the car's half width (2.1 m wide): a wall closer to the path than this is hit
    min_height_m: float = 0.15    # returns this high above the ground and up ... (the ground's own are below)
    max_height_m: float = 1.05    # ... to this are wall returns (the embedded walls are 1 m)
    tall_height_m: float = 1.2    # a ground cell with a return above this is a vehicle's (or a pole's), not a wall
    cell_m: float = 0.5
    min_points: int = 3           # this many wall returns in a corridor block it
    min_relative_score: float = 0.05  # a replacement needs at least this fraction of the chosen mode's score
    sensor_height_m: float = 2.5  # the clouds' origin is the sensor: the ground lies this far below it
    sensor_x_m: float = 1.3       # ... and this far ahead of the vehicle's origin (the trajectories' frame)

    @classmethod
    def from_config(cls, cfg: Any) -> KerbGuard:
        """``agent.kerb_guard`` (a mapping; None: the defaults) checked: unknown keys, types and ranges."""
        guard = typed(cls, cfg, "agent.kerb_guard")
        if guard.half_width_m <= 0 or guard.cell_m <= 0 or guard.min_points < 1:
            raise ConfigError("agent.kerb_guard: half_width_m and cell_m must be > 0, min_points >= 1")
        if not guard.min_height_m < guard.max_height_m < guard.tall_height_m:
            raise ConfigError("agent.kerb_guard: needs min_height_m < max_height_m < tall_height_m")
        if not 0.0 <= guard.min_relative_score <= 1.0:
            raise ConfigError("agent.kerb_guard.min_relative_score must be in [0, 1]")
        return guard

    def wall_points(self, cloud: np.ndarray) -> np.ndarray:
        """[M, 2] wall returns of ``cloud`` [N, 4] (ego axes, sensor origin) in the trajectories' frame."""
        points = np.asarray(cloud, dtype=np.float64).reshape(-1, 4)
        height = points[:, 2] + self.sensor_height_m
        standing = height >= self.min_height_m
        xy, height = points[standing, :2] + [self.sensor_x_m, 0.0], height[standing]
        if not len(xy):
            return xy
        cells = np.floor(xy / self.cell_m).astype(np.int64)
        _, cell_of, inverse = np.unique(cells, axis=0, return_index=True, return_inverse=True)
        tallest = np.full(len(cell_of), -np.inf)
        np.maximum.at(tallest, inverse.reshape(-1), height)
        wall = (height <= self.max_height_m) & (tallest[inverse.reshape(-1)] <= self.tall_height_m)
        return xy[wall]

    def blocked(self, walls: np.ndarray, trajectory: np.ndarray) -> bool:
        """Whether ``min_points`` wall returns lie within ``half_width_m`` of the path car → waypoints [W, 2]."""
        if len(walls) < self.min_points:
            return False
        path = path_through(np.asarray(trajectory, dtype=np.float64).reshape(-1, 2), 0.0)
        reach = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
        near = walls[np.linalg.norm(walls, axis=1) <= reach + self.half_width_m]
        if len(near) < self.min_points:
            return False
        along, across = project_onto(near, path)
        # Beside the path ahead of the car, not behind it nor beyond the plan's end (a wall ahead of a plan that
        # stops short of it is no contact; the projection clamps both ends).
        inside = (across <= self.half_width_m) & (along > 0.0) & (along < reach)
        return int(np.count_nonzero(inside)) >= self.min_points

    def choose(self, cloud: np.ndarray | None, modes: np.ndarray, scores: np.ndarray, chosen: int) -> int:
        """The mode to drive: ``chosen`` unless its corridor is blocked, else the highest-scoring mode with a clear
        corridor and at least ``min_relative_score`` × the chosen one's score; ``chosen`` when there is none."""
        if not self.enabled or cloud is None or len(cloud) == 0:
            return chosen
        walls = self.wall_points(cloud)
        if not self.blocked(walls, modes[chosen]):
            return chosen
        floor = self.min_relative_score * float(scores[chosen])
        for k in np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable"):
            if k != chosen and float(scores[k]) >= floor and not self.blocked(walls, modes[k]):
                return int(k)
        return chosen
