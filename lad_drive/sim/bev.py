"""Top-down view of the world (map raster, route, vehicles) for debugging and closed-loop videos."""

from __future__ import annotations

import cv2
import numpy as np

EGO_COLOUR = (255, 60, 200)
ROUTE_COLOUR = (255, 230, 0)


def route_overview(world, driven: np.ndarray, size_px: int = 300) -> np.ndarray:
    """The whole route from above: map raster scaled to ``size_px`` (long side), route in yellow, the drive in
    magenta. Used by ``lad-data synth``'s preview sheet."""
    raster = world.raster
    h, w = raster.colour.shape[:2]
    scale = size_px / max(h, w)
    image = cv2.resize(raster.colour, (max(1, int(w * scale)), max(1, int(h * scale))), interpolation=cv2.INTER_AREA)

    def px(points):
        return np.round(raster.to_px(points) * scale * 4).astype(np.int32)

    cv2.polylines(image, [px(world.scene.route.points)], False, ROUTE_COLOUR, 1, cv2.LINE_AA, shift=2)
    if len(driven) > 1:
        cv2.polylines(image, [px(driven)], False, EGO_COLOUR, 1, cv2.LINE_AA, shift=2)
    return image
