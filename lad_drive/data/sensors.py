"""Camera and LiDAR preparation as pure functions on numpy arrays.

The packer applies them to LMDrive files and the closed-loop agent applies *the same functions* to live sensor
data, so training and driving inputs cannot drift apart. Nothing here touches files. Sizes are parameters (from
config); the defaults are the paper's (LMDrive's) sizes for 800x600 cameras, and any raw size works.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from lad_drive.config import typed
from lad_drive.data.frames import lmdrive_lidar_to_ego

# Order of the four views stacked top to bottom in LMDrive's rgb_full image.
RGB_FULL_VIEWS: tuple[str, ...] = ("front", "left", "right", "rear")


@dataclass(frozen=True)
class CameraSizes:
    """Model input sizes. ``*_resize`` are (width, height) before the square centre crop of ``*_crop`` px.

    ``center_fraction`` is the width fraction of the *raw* front image cut out for the zoomed ``rgb_center``
    view (LMDrive: 128 of 800 px), which is then resized to ``center_size``.
    """

    front_resize: tuple[int, int] = (341, 256)
    front_crop: int = 224
    side_resize: tuple[int, int] = (195, 146)
    side_crop: int = 128
    center_fraction: float = 128.0 / 800.0
    center_size: int = 128

    @classmethod
    def from_config(cls, cfg: Mapping | None) -> CameraSizes:
        """Build from a config mapping (e.g. ``conf/pack/*.yaml: cameras``); missing keys keep the defaults."""
        sizes = typed(cls, cfg, "cameras")
        sizes.validate()
        return sizes

    def validate(self) -> None:
        for name, (w, h), crop in (
            ("front", self.front_resize, self.front_crop),
            ("side", self.side_resize, self.side_crop),
        ):
            if crop > min(w, h):
                raise ValueError(f"cameras.{name}_crop={crop} is larger than cameras.{name}_resize={w}x{h}")
        if not 0.0 < self.center_fraction <= 1.0:
            raise ValueError(f"cameras.center_fraction={self.center_fraction} must be in (0, 1]")

    def output_shape(self, view: str) -> tuple[int, int]:
        """(height, width) of a prepared view."""
        if view == "front":
            return self.front_crop, self.front_crop
        if view == "center":
            return self.center_size, self.center_size
        return self.side_crop, self.side_crop


def split_rgb_full(rgb_full: np.ndarray) -> dict[str, np.ndarray]:
    """Split LMDrive's vertical 4-view stack (front, left, right, rear; each H/4 rows) into views (no copies)."""
    if rgb_full.ndim != 3 or rgb_full.shape[0] % len(RGB_FULL_VIEWS):
        raise ValueError(f"rgb_full must be (4*H, W, 3), got {rgb_full.shape}")
    h = rgb_full.shape[0] // len(RGB_FULL_VIEWS)
    return {view: rgb_full[i * h : (i + 1) * h] for i, view in enumerate(RGB_FULL_VIEWS)}


def _resize(image: np.ndarray, size_wh: tuple[int, int]) -> np.ndarray:
    w, h = size_wh
    shrinking = w < image.shape[1] or h < image.shape[0]
    return cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR)


def center_crop(image: np.ndarray, crop_h: int, crop_w: int | None = None) -> np.ndarray:
    """Centre crop (rounding the offsets down, like torchvision's CenterCrop for even margins)."""
    crop_w = crop_h if crop_w is None else crop_w
    h, w = image.shape[:2]
    if crop_h > h or crop_w > w:
        raise ValueError(f"cannot crop {crop_h}x{crop_w} out of {h}x{w}")
    top = (h - crop_h) // 2
    left = (w - crop_w) // 2
    return image[top : top + crop_h, left : left + crop_w]


def resize_center_crop(image: np.ndarray, size_wh: tuple[int, int], crop: int) -> np.ndarray:
    """Resize to ``size_wh`` then take the square centre crop (LMDrive's front/side preparation)."""
    return np.ascontiguousarray(center_crop(_resize(image, size_wh), crop))


def center_view(front_raw: np.ndarray, sizes: CameraSizes) -> np.ndarray:
    """The zoomed 'focus' view: a square crop of the *unresized* front camera, resized to ``center_size``."""
    side = max(1, int(round(front_raw.shape[1] * sizes.center_fraction)))
    side = min(side, front_raw.shape[0], front_raw.shape[1])
    crop = center_crop(front_raw, side)
    if side != sizes.center_size:
        crop = _resize(crop, (sizes.center_size, sizes.center_size))
    return np.ascontiguousarray(crop)


def prepare_views(views: Mapping[str, np.ndarray], sizes: CameraSizes | None = None) -> dict[str, np.ndarray]:
    """Raw camera images {front, left, right, rear} (H, W, 3) -> the five model views at model input size."""
    sizes = sizes or CameraSizes()
    missing = [v for v in RGB_FULL_VIEWS if v not in views]
    if missing:
        raise ValueError(f"missing camera view(s) {missing}")
    out = {"front": resize_center_crop(views["front"], sizes.front_resize, sizes.front_crop)}
    for view in ("left", "right", "rear"):
        out[view] = resize_center_crop(views[view], sizes.side_resize, sizes.side_crop)
    out["center"] = center_view(views["front"], sizes)
    return out


def prepare_rgb_full(rgb_full: np.ndarray, sizes: CameraSizes | None = None) -> dict[str, np.ndarray]:
    """LMDrive ``rgb_full`` stack -> the five model views (see :func:`prepare_views`)."""
    return prepare_views(split_rgb_full(rgb_full), sizes)


def merge_lidar(
    lidar: np.ndarray,
    lidar_odd_previous: np.ndarray | None,
    ego_half_extent_m: float = 1.2,
) -> np.ndarray:
    """Full 360° sweep in ego axes: ``lidar[t]`` + ``lidar_odd[t-1]``, ego points and non-finite rows removed.

    Input rows are LMDrive raw sensor points (x, y, z, intensity); a point is the ego vehicle's own when both
    |x| and |y| are below ``ego_half_extent_m`` (LMDrive's rule). The result keeps the sensor origin and is
    float32 (N, 4) with x forward, y left, z up (``lad_drive.data.frames.lmdrive_lidar_to_ego``).
    """
    parts = [np.asarray(lidar, dtype=np.float32).reshape(-1, 4)]
    if lidar_odd_previous is not None:
        parts.append(np.asarray(lidar_odd_previous, dtype=np.float32).reshape(-1, 4))
    points = np.concatenate(parts, axis=0)
    finite = np.isfinite(points).all(axis=1)
    ego = (np.abs(points[:, 0]) < ego_half_extent_m) & (np.abs(points[:, 1]) < ego_half_extent_m)
    return np.ascontiguousarray(lmdrive_lidar_to_ego(points[finite & ~ego]), dtype=np.float32)
