"""Pinhole cameras of the LMDrive rig rendered from the world state.

The ground (road surface, markings) is the scene's top-down raster warped by the ground-plane homography of each
camera (one ``cv2.warpPerspective`` per view); vehicles are drawn on top as shaded 3-D boxes, far to near.
Camera mounts are in CARLA's vehicle frame (x forward, y right, z up); yaw is positive to the right.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from lad_drive.errors import ConfigError
from lad_drive.sim.raster import MapRaster

NEAR_PLANE_M = 0.3


@dataclass(frozen=True)
class BoxActor:
    """Anything the sensors see as a box standing on the ground (world frame, heading like highway-env)."""

    actor_id: int
    x: float
    y: float
    heading: float
    length: float
    width: float
    height: float
    kind: int = 0  # 0 vehicle, 1 walker, 2 traffic-light part
    base: float = 0.0  # height of the bottom face (a light head sits on its pole)
    colour: tuple | None = None  # RGB; None = the palette colour of actor_id

    @cached_property
    def corners(self) -> np.ndarray:
        """[8, 3] world corners (bottom 4 then top 4), computed once per tick for all sensors."""
        return _box_corners(self)


def box_corners(actor: BoxActor) -> np.ndarray:
    """[8, 3] world corners (bottom 4 then top 4)."""
    return actor.corners


def _box_corners(actor: BoxActor) -> np.ndarray:
    c, s = math.cos(actor.heading), math.sin(actor.heading)
    hl, hw = actor.length / 2.0, actor.width / 2.0
    local = np.array([[hl, -hw], [hl, hw], [-hl, hw], [-hl, -hw]])
    xy = np.stack([actor.x + c * local[:, 0] - s * local[:, 1], actor.y + s * local[:, 0] + c * local[:, 1]], 1)
    bottom = np.concatenate([xy, np.full((4, 1), actor.base)], 1)
    top = np.concatenate([xy, np.full((4, 1), actor.base + actor.height)], 1)
    return np.concatenate([bottom, top])


class CameraRig:
    """Renders front/left/right/rear (or whatever ``sensors.cameras.views`` lists) for one ego pose."""

    def __init__(self, camera_cfg, brightness: float = 1.0):
        self.cfg = camera_cfg
        self.width, self.height = int(camera_cfg.width), int(camera_cfg.height)
        if self.width < 8 or self.height < 8:
            raise ConfigError(f"sensors.cameras width/height must be >= 8 pixels, got {self.width}x{self.height}")
        self.focal = self.width / 2.0 / math.tan(math.radians(float(camera_cfg.fov_deg)) / 2.0)
        self.cx, self.cy = self.width / 2.0, self.height / 2.0
        self.views = {name: dict(v) for name, v in camera_cfg.views.items()}
        scale = brightness
        self.sky = np.array([round(c * scale) for c in camera_cfg.colours.sky], np.float32)
        self.ground = tuple(int(round(c * scale)) for c in camera_cfg.colours.ground)
        self.vehicle_colours = [tuple(int(round(c * scale)) for c in rgb) for rgb in camera_cfg.colours.vehicle]
        self._row_alpha = self._haze_rows(float(camera_cfg.max_distance_m))

    def _haze_rows(self, max_distance: float) -> dict[float, tuple[int, int, np.ndarray]]:
        """Per mount height: (first ground row, first fully visible row, alpha of the haze rows in between).

        Rows above the horizon are sky; ground farther than ``max_distance`` fades into the sky colour.
        """
        out = {}
        rows = np.arange(self.height) + 0.5 - self.cy
        for view in self.views.values():
            h = float(view["z"])
            with np.errstate(divide="ignore"):
                dist = np.where(rows > 0, self.focal * h / np.maximum(rows, 1e-6), np.inf)
            alpha = np.clip((max_distance - dist) / (0.3 * max_distance), 0.0, 1.0).astype(np.float32)
            first = int(np.argmax(alpha > 0)) if (alpha > 0).any() else self.height
            full = int(np.argmax(alpha >= 1.0)) if (alpha >= 1.0).any() else self.height
            out[h] = (first, full, alpha[first:full])
        return out

    def _pose(self, view: dict, ego_xy: np.ndarray, ego_heading: float) -> tuple[np.ndarray, float, float]:
        c, s = math.cos(ego_heading), math.sin(ego_heading)
        mx, my = float(view["x"]), float(view["y"])
        position = np.array([ego_xy[0] + c * mx - s * my, ego_xy[1] + s * mx + c * my])
        return position, ego_heading + math.radians(float(view["yaw_deg"])), float(view["z"])

    def render(self, raster: MapRaster, ego_xy: np.ndarray, ego_heading: float,
               actors: list[BoxActor]) -> dict[str, np.ndarray]:
        return {name: self._render_view(view, raster, ego_xy, ego_heading, actors) for name, view in self.views.items()}

    def _render_view(self, view, raster, ego_xy, ego_heading, actors) -> np.ndarray:
        pos, yaw, height = self._pose(view, ego_xy, ego_heading)
        fwd = np.array([math.cos(yaw), math.sin(yaw)])
        right = np.array([-math.sin(yaw), math.cos(yaw)])
        k = np.array([[self.focal, 0.0, self.cx], [0.0, self.focal, self.cy], [0.0, 0.0, 1.0]])
        m = np.array([[right[0], right[1], -right @ pos], [0.0, 0.0, height], [fwd[0], fwd[1], -fwd @ pos]])
        first, full, alpha = self._row_alpha[height]
        image = np.empty((self.height, self.width, 3), np.uint8)
        image[:first] = self.sky.astype(np.uint8)
        if first < self.height:
            # Warp only the rows that show ground: shift the output rows by `first`.
            shift = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, -first], [0.0, 0.0, 1.0]])
            homography = shift @ k @ m @ raster.world_from_px()
            image[first:] = cv2.warpPerspective(raster.colour, homography, (self.width, self.height - first),
                                                flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                                borderValue=self.ground)
            if full > first:
                band = image[first:full].astype(np.float32)
                a = alpha[:, None, None]
                image[first:full] = (band * a + self.sky[None, None, :] * (1.0 - a)).astype(np.uint8)
        self._draw_actors(image, pos, fwd, right, height, actors)
        return image

    def _draw_actors(self, image, pos, fwd, right, height, actors) -> None:
        max_d = float(self.cfg.max_distance_m)
        drawn = []
        for actor in actors:
            d = np.array([actor.x, actor.y]) - pos
            dist = float(np.hypot(*d))
            if dist > max_d or fwd @ d < -max(actor.length, 1.0):
                continue
            drawn.append((dist, actor))
        for _, actor in sorted(drawn, key=lambda t: -t[0]):
            corners = box_corners(actor)
            rel = corners[:, :2] - pos
            zc = rel @ fwd
            if np.all(zc < NEAR_PLANE_M):
                continue
            xc = rel @ right
            yc = height - corners[:, 2]
            zc = np.maximum(zc, NEAR_PLANE_M)
            uv = np.stack([self.cx + self.focal * xc / zc, self.cy + self.focal * yc / zc], 1)
            uv = np.clip(uv, -4 * self.width, 5 * self.width)
            colour = actor.colour or self.vehicle_colours[actor.actor_id % len(self.vehicle_colours)]
            hull = cv2.convexHull(np.round(uv * 4).astype(np.int32))
            shade = tuple(int(c * 0.7) for c in colour)
            cv2.fillConvexPoly(image, hull, shade, cv2.LINE_AA, shift=2)
            top = np.round(uv[4:] * 4).astype(np.int32)
            cv2.fillConvexPoly(image, cv2.convexHull(top), colour, cv2.LINE_AA, shift=2)
            cv2.polylines(image, [hull], True, tuple(int(c * 0.4) for c in colour), 1, cv2.LINE_AA, shift=2)


def stack_rgb_full(views: dict[str, np.ndarray], order: tuple[str, ...] = ("front", "left", "right", "rear")) -> np.ndarray:
    """LMDrive's rgb_full: the views stacked vertically, top to bottom front, left, right, rear."""
    return np.concatenate([views[v] for v in order], axis=0)
