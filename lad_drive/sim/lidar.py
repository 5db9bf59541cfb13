"""Ray-cast LiDAR: ground plane, road-edge barriers and vehicle boxes, vectorised over azimuths x segments.

Each world tick returns half a sweep, as CARLA's LiDAR does in LMDrive's setup (10 Hz rotation, 20 Hz ticks):
``half=0`` covers azimuths in front of the sensor's lateral axis, ``half=1`` the rear half. Points come out in
the LMDrive raw sensor frame (``frames.ego_to_lmdrive_lidar`` of ego axes, origin at the sensor).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from lad_drive.data.frames import ego_to_lmdrive_lidar
from lad_drive.sim.cameras import BoxActor, box_corners


def barrier_segments(polylines: list[np.ndarray], tolerance_m: float = 0.05) -> np.ndarray:
    """[S, 2, 2] segments of the road-edge polylines, simplified (straight edges become one segment)."""
    segs = []
    for p in polylines:
        if len(p) < 2:
            continue
        simple = cv2.approxPolyDP(np.asarray(p, np.float32).reshape(-1, 1, 2), tolerance_m, False).reshape(-1, 2)
        segs.append(np.stack([simple[:-1], simple[1:]], axis=1).astype(np.float64))
    return np.concatenate(segs) if segs else np.zeros((0, 2, 2))


class Lidar:
    def __init__(self, lidar_cfg, barriers: np.ndarray, rng: np.random.Generator):
        self.cfg = lidar_cfg
        self.range = float(lidar_cfg.range_m)
        self.mount = np.array([float(lidar_cfg.x), float(lidar_cfg.y)])  # vehicle frame, y right
        self.height = float(lidar_cfg.z)
        self.elevations = np.radians(np.linspace(float(lidar_cfg.lower_fov_deg), float(lidar_cfg.upper_fov_deg),
                                                 int(lidar_cfg.channels)))
        res = float(lidar_cfg.azimuth_resolution_deg)
        n_half = int(round(180.0 / res))
        # Ego-frame azimuths (CCW positive, 0 = forward): half 0 = [-90, 90), half 1 = [90, 270).
        base = np.radians(-90.0 + res * np.arange(n_half))
        self.azimuths = (base, base + math.pi)
        self.barriers = barriers
        self.rng = rng

    def sweep(self, ego_xy: np.ndarray, ego_heading: float, actors: list[BoxActor], half: int) -> np.ndarray:
        """float32 [N, 4] (x, y, z, intensity) in the LMDrive raw sensor frame."""
        c, s = math.cos(ego_heading), math.sin(ego_heading)
        origin = np.array([ego_xy[0] + c * self.mount[0] - s * self.mount[1],
                           ego_xy[1] + s * self.mount[0] + c * self.mount[1]])
        az = self.azimuths[half]
        world_angle = ego_heading - az  # ego frame is CCW-positive, the world heading clockwise
        dirs = np.stack([np.cos(world_angle), np.sin(world_angle)], 1)  # [A, 2]

        segs, heights, intens = self._segments(origin, actors)
        t_hit = np.full(len(az), np.inf)
        h_hit = np.zeros(len(az))
        i_hit = np.zeros(len(az))
        if len(segs):
            p = segs[:, 0] - origin  # [S, 2]
            e = segs[:, 1] - segs[:, 0]
            denom = dirs[:, None, 0] * e[None, :, 1] - dirs[:, None, 1] * e[None, :, 0]  # cross(d, e)
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (p[None, :, 0] * e[None, :, 1] - p[None, :, 1] * e[None, :, 0]) / denom
                u = (p[None, :, 0] * dirs[:, None, 1] - p[None, :, 1] * dirs[:, None, 0]) / denom
            valid = (np.abs(denom) > 1e-9) & (t > 0.05) & (u >= 0.0) & (u <= 1.0) & (t < self.range)
            t = np.where(valid, t, np.inf)
            j = np.argmin(t, axis=1)
            t_hit = t[np.arange(len(az)), j]
            h_hit = heights[j]
            i_hit = intens[j]
        tan_e = np.tan(self.elevations)[None, :]  # [1, C]
        z_at_obstacle = self.height + t_hit[:, None] * tan_e  # [A, C]
        hits_obstacle = np.isfinite(t_hit)[:, None] & (z_at_obstacle >= 0.0) & (z_at_obstacle <= h_hit[:, None])
        with np.errstate(divide="ignore"):
            t_ground = np.where(tan_e < 0, self.height / np.maximum(-tan_e, 1e-9), np.inf)
        t_ground = np.broadcast_to(t_ground, z_at_obstacle.shape)
        hits_ground = ~hits_obstacle & (t_ground < self.range)  # below an obstacle's top it hits first
        dist = np.where(hits_obstacle, t_hit[:, None], t_ground)
        intensity = np.where(hits_obstacle, i_hit[:, None], float(self.cfg.ground_intensity))
        keep = hits_obstacle | hits_ground
        a_idx, c_idx = np.nonzero(keep)
        r = dist[a_idx, c_idx] + self.rng.normal(0.0, float(self.cfg.noise_std_m), len(a_idx))
        x = r * np.cos(az[a_idx])
        y = r * np.sin(az[a_idx])
        z = r * tan_e[0, c_idx]
        points = np.stack([x, y, z, intensity[a_idx, c_idx]], 1).astype(np.float32)
        return ego_to_lmdrive_lidar(points)

    def _segments(self, origin: np.ndarray, actors: list[BoxActor]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        parts, heights, intens = [], [], []
        if len(self.barriers):
            mid = self.barriers.mean(axis=1)
            near = np.linalg.norm(mid - origin, axis=1) < self.range
            b = self.barriers[near]
            parts.append(b)
            heights.append(np.full(len(b), float(self.cfg.barrier_height_m)))
            intens.append(np.full(len(b), float(self.cfg.barrier_intensity)))
        for actor in actors:
            if np.hypot(actor.x - origin[0], actor.y - origin[1]) > self.range:
                continue
            xy = box_corners(actor)[:4, :2]
            parts.append(np.stack([xy, np.roll(xy, -1, axis=0)], 1))
            heights.append(np.full(4, actor.height))
            intens.append(np.full(4, float(self.cfg.vehicle_intensity)))
        if not parts:
            return np.zeros((0, 2, 2)), np.zeros(0), np.zeros(0)
        return np.concatenate(parts), np.concatenate(heights), np.concatenate(intens)
