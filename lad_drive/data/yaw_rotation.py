"""Yaw-rotation augmentation: the clip as the car would have sensed it with its heading turned by δ, and the path
the expert drove, seen from that heading.

Why: the expert always drives along its lane, so every training frame looks down the road. Closed loop, a small
bias in the predicted waypoints turns the car a few degrees off the road, and a model that has never seen the road
from an angle keeps drawing "straight ahead" — in its own frame — and drives off (measured: docs/results.md §8, a
straight two-lane road left at 12° with p̂ = LANEFOLLOW 0.99). Rotating the sensors about the vertical axis is
exact for cameras (a homography, whatever the depth: K·R·K⁻¹) and for the LiDAR (a rotation of the points), and
the expert's future positions are the same points in the turned frame — the way back to the lane — so the
augmented clip is a true demonstration of turning back, with no simulator in the loop (the "shifted and rotated
views" of Bojarski et al., "End to end learning for self-driving cars", 2016, rotation part only: a lateral shift
would need depth for the cameras, and one exact for the LiDAR alone measured worse, docs/results.md §11).

The rotation turns the car by δ counter-clockwise (left, the project's yaw sign) about its own origin; camera mount
offsets (≈ 1.3 m ahead) make that a 0.2 m shift for 8°, which is neglected. Works on C1 clips and on feature-cache
clips, whose encoder tokens of every configured offset are cached beside the plain ones (``vision_tokens_yaw``,
[K, T, N, C] in the order of ``augment.yaw.offsets_deg``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lad_drive.config import select
from lad_drive.constants import ROAD_BEV_HI, ROAD_BEV_LO
from lad_drive.data.frames import grid_cells, grid_centres
from lad_drive.data.sensors import CameraSizes
from lad_drive.errors import ConfigError

YAW_TOKENS = "vision_tokens_yaw"


def view_focal_lengths(sizes: CameraSizes, fov_deg: float) -> dict[str, float]:
    """Focal length (px) of every packed view: front and side views are resized raw images (then centre-cropped,
    which keeps the focal length), the centre view is a ``center_fraction`` crop of the raw front image resized to
    ``center_size``. ``fov_deg`` is the raw cameras' horizontal field of view."""
    if not 0.0 < float(fov_deg) < 180.0:
        raise ConfigError(f"data.features.augment.yaw.camera_fov_deg must be in (0, 180), got {fov_deg}")
    tan_half = math.tan(math.radians(float(fov_deg)) / 2.0)
    front = float(sizes.front_resize[0]) / 2.0 / tan_half
    side = float(sizes.side_resize[0]) / 2.0 / tan_half
    center = float(sizes.center_size) / (2.0 * float(sizes.center_fraction) * tan_half)
    return {"front": front, "left": side, "right": side, "rear": side, "center": center}


def yaw_homography(delta_rad: float, focal_px: float, width: int, height: int) -> np.ndarray:
    """3×3 map from a view's pixels to the pixels of the same camera turned left by ``delta_rad`` (principal point
    at the image centre). A ray at horizontal angle θ (right positive) appears at θ + δ: things move right."""
    c, s, f = math.cos(delta_rad), math.sin(delta_rad), float(focal_px)
    centred = np.array([[c, 0.0, f * s], [0.0, 1.0, 0.0], [-s / f, 0.0, c]])
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    shift = np.array([[1.0, 0.0, cx], [0.0, 1.0, cy], [0.0, 0.0, 1.0]])
    unshift = np.array([[1.0, 0.0, -cx], [0.0, 1.0, -cy], [0.0, 0.0, 1.0]])
    return shift @ centred @ unshift


def rotate_images(images: np.ndarray, delta_rad: float, focal_px: float) -> np.ndarray:
    """uint8 [T, H, W, 3] seen by the camera turned left by ``delta_rad``; pixels from outside the original view
    repeat its border."""
    import cv2

    images = np.asarray(images)
    if images.ndim != 4 or images.dtype != np.uint8:
        raise ValueError(f"expected uint8 [T, H, W, 3] images, got {images.dtype} {images.shape}")
    h, w = images.shape[1:3]
    matrix = yaw_homography(delta_rad, focal_px, w, h)
    return np.stack([cv2.warpPerspective(frame, matrix, (w, h), flags=cv2.INTER_LINEAR,
                                         borderMode=cv2.BORDER_REPLICATE) for frame in images])


def move_grid(grids: np.ndarray, delta_rad: float) -> np.ndarray:
    """Ego-frame grids [..., C, C] (ROAD_BEV_LO … ROAD_BEV_HI, row = x, column = y; e.g. [T, C, C] road grids)
    seen from the car turned left by ``delta_rad``: each new cell takes the old cell under its centre (nearest);
    cells whose centre falls outside the old grid are NaN (unknown)."""
    grids = np.asarray(grids, dtype=np.float32)
    cells = grids.shape[-1]
    centres = grid_centres(ROAD_BEV_LO, ROAD_BEV_HI, cells)
    old = rotate_xy(centres, -delta_rad)  # where each new centre was (the inverse turn)
    index, inside = grid_cells(old, ROAD_BEV_LO, ROAD_BEV_HI, cells)
    index = np.clip(index, 0, cells - 1)
    out = grids[..., index[..., 0], index[..., 1]]
    out[..., ~inside] = np.nan
    return out


def rotate_xy(array: np.ndarray, delta_rad: float) -> np.ndarray:
    """Points whose last axis starts with (x forward, y left) in the frame turned left by ``delta_rad``
    (R(−δ)·p); further columns are kept."""
    out = np.array(array, dtype=np.asarray(array).dtype, copy=True)
    if out.size == 0:
        return out
    c, s = math.cos(delta_rad), math.sin(delta_rad)
    x, y = np.asarray(array)[..., 0], np.asarray(array)[..., 1]
    out[..., 0] = c * x + s * y
    out[..., 1] = -s * x + c * y
    return out


def rotate_clip(clip: Mapping[str, Any], delta_rad: float, focal_px: Mapping[str, float] | None,
                token_index: int | None = None) -> dict[str, Any]:
    """The clip of the same drive with the car's heading turned left by ``delta_rad`` (a new dict): every point p of
    the expert's frame is R(−δ)·p.

    Cameras by their homography (``focal_px`` per view), LiDAR points and actor boxes turned, the waypoints, the
    target point and the route ahead turned (the same places, seen from the turned car) and ``yaw_offset`` += δ.
    The ego status reads yaw changes only, so it is unchanged; labels stay: the manoeuvre is the same. A
    feature-cache clip takes the cached tokens of offset ``token_index`` instead of turning sensors."""
    out = dict(clip)
    out["yaw_offset"] = float(clip.get("yaw_offset", 0.0)) + delta_rad  # the window's rotation: model.heading_head's target

    def move(points: np.ndarray) -> np.ndarray:
        return rotate_xy(np.asarray(points), delta_rad)

    for name in ("waypoints", "target_point", "route_ahead"):
        if name in clip:
            out[name] = move(clip[name])
    if clip.get("road_bev") is not None:  # the drivable-area grids [T, C, C]
        out["road_bev"] = move_grid(clip["road_bev"], delta_rad)
    if clip.get("lidar") is not None:
        out["lidar"] = [move(points) for points in clip["lidar"]]
    if clip.get("actors") is not None:
        boxes = []
        for rows in clip["actors"]:
            moved = move(rows)
            if moved.size:
                moved[:, 2] = np.asarray(rows)[:, 2] - delta_rad  # (x, y, yaw, ...): headings seen from the turned car
            boxes.append(moved)
        out["actors"] = boxes
    if "vision_tokens" in clip:
        if YAW_TOKENS not in clip or token_index is None:
            raise ConfigError("data.features.augment.yaw.probability > 0 on a feature cache built without its rotated "
                              "tokens: rebuild it (the pipeline's cache_features stage does when the offsets change)")
        out["vision_tokens"] = np.asarray(clip[YAW_TOKENS][token_index])
        return out
    cameras = [k for k in clip if k.startswith("rgb_")]
    if delta_rad == 0.0 or not cameras:
        return out
    if focal_px is None:
        raise ConfigError("yaw rotation of camera images needs the packed views' focal lengths (the shard "
                          "manifest's camera sizes and augment.yaw.camera_fov_deg)")
    for key in cameras:
        view = key[len("rgb_"):]
        if view not in focal_px:
            raise ConfigError(f"yaw rotation: no focal length for camera view {view!r}")
        out[key] = rotate_images(np.asarray(clip[key]), delta_rad, focal_px[view])
    return out


def _active_yaw(features_cfg: Any) -> Any:
    """The ``augment.yaw`` block of a ``data.features`` node when its ``probability`` is > 0, else None."""
    yaw = select(select(features_cfg, "augment", {}) or {}, "yaw", {}) or {}
    p = float(select(yaw, "probability", 0.0) or 0.0)
    if not 0.0 <= p <= 1.0:
        raise ConfigError(f"data.features.augment.yaw.probability must be in [0, 1], got {p}")
    return yaw if p > 0.0 else None


def yaw_offsets(features_cfg: Any) -> tuple[float, ...]:
    """``augment.yaw.offsets_deg`` of a ``data.features`` node when ``augment.yaw.probability`` > 0, else () — the
    offsets (degrees) a feature cache must hold tokens for."""
    yaw = _active_yaw(features_cfg)
    if yaw is None:
        return ()
    offsets = tuple(float(d) for d in (select(yaw, "offsets_deg", ()) or ()))
    if not offsets or any(d == 0.0 or abs(d) >= 45.0 for d in offsets):
        raise ConfigError(f"data.features.augment.yaw.offsets_deg must be non-zero angles under 45°, got {list(offsets)}")
    return offsets


def require_rotated_windows(features_cfg: Any, switch: str) -> None:
    """A ConfigError unless ``data.features`` rotates training windows: what learns the rotation's angle
    (``switch``, e.g. ``model.heading_head.enabled``) would otherwise only ever see the target 0."""
    if not yaw_offsets(features_cfg):
        raise ConfigError(f"{switch} needs yaw-rotated training windows to learn from: set "
                          "data.features.augment.yaw.probability > 0")


def camera_sizes_of_shards(shards_dir: str | None) -> CameraSizes:
    """The packed views' sizes that `lad-data pack` recorded in the shard manifest (rotating camera images needs
    their focal lengths); a ConfigError when there is no manifest or it records none."""
    from lad_drive.data.shards import ShardManifest

    if not shards_dir or not (Path(str(shards_dir)) / "manifest.json").is_file():
        raise ConfigError(f"yaw augmentation needs the shard manifest's camera sizes: no manifest in "
                          f"data.shards_dir={shards_dir}")
    cameras = ShardManifest.load(str(shards_dir)).config.get("cameras")
    if not cameras:
        raise ConfigError(f"yaw augmentation needs the camera sizes of {shards_dir}/manifest.json: it records none "
                          "(pack the shards again with `lad-data pack`)")
    return CameraSizes.from_config(cameras)


def choose_offset(offsets: Sequence[float], probability: float, draw: float, pick: float) -> int | None:
    """Index of the yaw offset to apply for uniform draws ``draw`` (rotate when < probability) and ``pick``."""
    if not offsets or draw >= probability:
        return None
    return min(int(pick * len(offsets)), len(offsets) - 1)
