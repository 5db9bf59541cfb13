"""Bird's-eye frames of what the agent saw and planned (closed-loop ``--gif``), drawn with OpenCV.

One frame per drawn tick, in the ego frame (x forward = up, y left = left): LiDAR points, every diffusion mode
shaded by its confidence (white → red, as in the paper's Fig. 4), the selected trajectory, the aim point of the
controller and the route target point, with the meta-action distribution p̂ and the control as an inset.
OpenCV keeps it cheap enough to draw while driving; the GIF is assembled with Pillow.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from lad_drive.agent.agent import TickInfo
from lad_drive.constants import LATERAL_ACTION_SHORT

# Drawing constants (pixels / colours) — presentation only, nothing here changes driving.
PX_PER_M = 8
BACKGROUND = (24, 24, 28)
LIDAR_COLOUR = (150, 150, 150)
SELECTED_COLOUR = (40, 220, 255)
TARGET_COLOUR = (80, 200, 80)
EGO_COLOUR = (240, 240, 240)
TEXT_COLOUR = (235, 235, 235)
BAR_COLOUR = (60, 140, 240)
EGO_SIZE_M = (4.9, 2.1)


class BevRenderer:
    """Draws :class:`TickInfo` snapshots; ``view_m`` = (x_min, x_max, y_min, y_max) in the ego frame."""

    def __init__(self, view_m: Sequence[float]):
        self.x_min, self.x_max, self.y_min, self.y_max = (float(v) for v in view_m)
        self.height = int(round((self.x_max - self.x_min) * PX_PER_M))
        self.width = int(round((self.y_max - self.y_min) * PX_PER_M))

    def to_pixels(self, points_ego: np.ndarray) -> np.ndarray:
        """Ego (x fwd, y left) → image (col, row): forward is up, left is left."""
        p = np.asarray(points_ego, dtype=np.float64).reshape(-1, 2)
        cols = (self.y_max - p[:, 1]) * PX_PER_M
        rows = (self.x_max - p[:, 0]) * PX_PER_M
        return np.stack([cols, rows], axis=-1).round().astype(np.int32)

    def _polyline(self, image, points, colour, thickness):
        px = self.to_pixels(points)
        cv2.polylines(image, [px.reshape(-1, 1, 2)], False, colour, thickness, cv2.LINE_AA)

    def draw(self, info: TickInfo, title: str = "") -> np.ndarray:
        """An RGB uint8 frame of one tick."""
        image = np.full((self.height, self.width, 3), BACKGROUND, dtype=np.uint8)
        if info.lidar is not None and len(info.lidar):
            px = self.to_pixels(info.lidar[:, :2])
            keep = (px[:, 0] >= 0) & (px[:, 0] < self.width) & (px[:, 1] >= 0) & (px[:, 1] < self.height)
            image[px[keep, 1], px[keep, 0]] = LIDAR_COLOUR
        half_l, half_w = EGO_SIZE_M[0] / 2, EGO_SIZE_M[1] / 2
        box = np.array([[half_l, half_w], [half_l, -half_w], [-half_l, -half_w], [-half_l, half_w]])
        cv2.fillPoly(image, [self.to_pixels(box).reshape(-1, 1, 2)], EGO_COLOUR)
        if info.modes is not None:
            scores = info.mode_scores if info.mode_scores is not None else np.ones(len(info.modes))
            top = float(np.max(scores)) if len(scores) else 1.0
            for k in np.argsort(scores):
                shade = float(scores[k]) / top if top > 0 else 0.0
                colour = (255, int(255 * (1 - shade)), int(255 * (1 - shade)))  # white (low) → red (high)
                self._polyline(image, np.vstack([[0.0, 0.0], info.modes[k]]), colour, 1)
        if info.trajectory is not None:
            self._polyline(image, np.vstack([[0.0, 0.0], info.trajectory]), SELECTED_COLOUR, 2)
        if info.decision is not None:
            col, row = self.to_pixels(np.asarray(info.decision.aim))[0]
            cv2.circle(image, (int(col), int(row)), 4, SELECTED_COLOUR, -1, cv2.LINE_AA)
        if info.target_point is not None:
            col, row = self.to_pixels(np.asarray(info.target_point))[0]
            cv2.drawMarker(image, (int(col), int(row)), TARGET_COLOUR, cv2.MARKER_CROSS, 12, 2)
        self._inset(image, info, title)
        return image

    def _inset(self, image: np.ndarray, info: TickInfo, title: str) -> None:
        font = cv2.FONT_HERSHEY_SIMPLEX
        lines = [title, f"t={info.timestamp:5.1f}s  frames={info.buffer_frames}", info.instruction[:48]]
        if info.control is not None:
            c = info.control
            lines.append(f"steer {c.steer:+.2f} thr {c.throttle:.2f} brk {c.brake:.2f}")
        for i, line in enumerate(line for line in lines if line):
            cv2.putText(image, line, (6, 16 + 16 * i), font, 0.42, TEXT_COLOUR, 1, cv2.LINE_AA)
        if info.action_probs is None:
            return
        bar_w, bar_h, gap = 14, 40, 6
        left = self.width - len(LATERAL_ACTION_SHORT) * (bar_w + gap) - 4
        base = self.height - 22
        for i, (label, p) in enumerate(zip(LATERAL_ACTION_SHORT, info.action_probs)):
            x = left + i * (bar_w + gap)
            cv2.rectangle(image, (x, base - int(bar_h * float(p))), (x + bar_w, base), BAR_COLOUR, -1)
            cv2.putText(image, label, (x - 2, base + 14), font, 0.32, TEXT_COLOUR, 1, cv2.LINE_AA)


def save_gif(frames: Sequence[np.ndarray], path: str | Path, fps: float) -> Path:
    """Write RGB frames as an animated GIF (Pillow)."""
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return path
