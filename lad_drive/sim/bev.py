"""Top-down view of the world (map raster, route, vehicles) for debugging and closed-loop videos."""

from __future__ import annotations

import cv2
import numpy as np

EGO_COLOUR = (255, 60, 200)
TRAFFIC_COLOUR = (60, 200, 255)
ROUTE_COLOUR = (255, 230, 0)


def render_bev(world, size_px: int = 400, span_m: float = 80.0) -> np.ndarray:
    """An RGB image centred on the ego, ``span_m`` across, north (-y world) up."""
    raster = world.raster
    ppm_out = size_px / span_m
    centre = np.asarray(world.ego.position, dtype=np.float64)
    # out pixel -> world: x = cx + (u - size/2)/ppm, y = cy + (v - size/2)/ppm; world -> raster px
    scale = raster.px_per_m / ppm_out
    m = np.array([[scale, 0.0, (centre[0] - raster.origin[0]) * raster.px_per_m - scale * size_px / 2],
                  [0.0, scale, (centre[1] - raster.origin[1]) * raster.px_per_m - scale * size_px / 2]])
    image = cv2.warpAffine(raster.colour, m, (size_px, size_px), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                           borderValue=(0, 0, 0))

    def px(points):
        return np.round(((np.asarray(points) - centre) * ppm_out + size_px / 2) * 4).astype(np.int32)

    cv2.polylines(image, [px(world.scene.route.points)], False, ROUTE_COLOUR, 1, cv2.LINE_AA, shift=2)
    for v in world.traffic:
        cv2.fillConvexPoly(image, px(v.polygon()[:4]), TRAFFIC_COLOUR, cv2.LINE_AA, shift=2)
    cv2.fillConvexPoly(image, px(world.ego.polygon()[:4]), EGO_COLOUR, cv2.LINE_AA, shift=2)
    return image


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
