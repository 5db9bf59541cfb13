"""Top-down rasters of a scene: the colour ground texture the cameras warp, and on-road masks for infractions.

Drawn once per route with OpenCV; afterwards every query is a pixel lookup, which keeps the world fast.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from lad_drive.data.frames import grid_centres
from lad_drive.sim.scene import Scene, _border


@dataclass
class MapRaster:
    origin: tuple[float, float]  # world (x, y) of pixel (0, 0)'s corner
    px_per_m: float
    colour: np.ndarray  # H x W x 3 uint8 RGB
    drivable: np.ndarray  # H x W uint8 (1 = road surface, incl. junction areas)
    route_lanes: np.ndarray  # H x W uint8 (1 = lanes of the route's roads in the driving direction, junctions)

    def to_px(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64)
        return (p - np.asarray(self.origin)) * self.px_per_m

    def lookup(self, mask: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Mask values at world points (0 outside the raster)."""
        px = np.floor(self.to_px(np.atleast_2d(points))).astype(np.int64)
        h, w = mask.shape
        ok = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
        out = np.zeros(len(px), dtype=mask.dtype)
        out[ok] = mask[px[ok, 1], px[ok, 0]]
        return out

    def world_from_px(self) -> np.ndarray:
        """3x3 affine: raster pixel (u, v, 1) -> world (x, y, 1)."""
        s = 1.0 / self.px_per_m
        return np.array([[s, 0.0, self.origin[0]], [0.0, s, self.origin[1]], [0.0, 0.0, 1.0]])


def _strip_polygon(polyline: np.ndarray, half_width: float) -> np.ndarray:
    return np.concatenate([_border(polyline, -half_width), _border(polyline, half_width)[::-1]])


def _dashes(polyline: np.ndarray, dash: float, gap: float) -> list[np.ndarray]:
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(polyline, axis=0), axis=1))])
    out = []
    start = 0.0
    while start < s[-1]:
        stop = min(start + dash, s[-1])
        q = np.linspace(start, stop, 4)
        out.append(np.stack([np.interp(q, s, polyline[:, 0]), np.interp(q, s, polyline[:, 1])], axis=1))
        start += dash + gap
    return out


def _extended_polylines(scene: Scene, extension: float) -> list[np.ndarray]:
    """Lane centrelines, prolonged straight by ``extension`` m at dead ends: the roads go on beyond the scene
    (the ego's box sticks out behind the route start, traffic leaves through arm ends)."""
    graph = scene.network.graph
    has_incoming = {to for tos in graph.values() for to in tos}
    out = []
    for sl in scene.lanes:
        p = sl.polyline
        d = sl.definition
        if d.start_node not in has_incoming:
            u = (p[0] - p[1]) / max(np.linalg.norm(p[0] - p[1]), 1e-9)
            p = np.concatenate([[p[0] + extension * u], p])
        if not graph.get(d.end_node):
            u = (p[-1] - p[-2]) / max(np.linalg.norm(p[-1] - p[-2]), 1e-9)
            p = np.concatenate([p, [p[-1] + extension * u]])
        out.append(p)
    return out


def build_raster(scene: Scene, world_cfg, camera_cfg, brightness: float = 1.0) -> MapRaster:
    """Rasterise lanes, junction areas and markings of ``scene``."""
    ppm = float(world_cfg.map_raster.px_per_m)
    x0, y0, x1, y1 = scene.bounds(float(world_cfg.map_raster.margin_m))
    w, h = int(np.ceil((x1 - x0) * ppm)), int(np.ceil((y1 - y0) * ppm))
    raster = MapRaster((x0, y0), ppm, np.zeros((h, w, 3), np.uint8), np.zeros((h, w), np.uint8),
                       np.zeros((h, w), np.uint8))
    colours = camera_cfg.colours

    def col(name):
        return tuple(int(round(c * brightness)) for c in colours[name])

    raster.colour[:] = col("ground")

    def poly_px(points):
        return np.round(raster.to_px(points) * 8).astype(np.int32)  # 3 fractional bits

    tol = float(world_cfg.infractions.lane_tolerance_m)
    polylines = _extended_polylines(scene, float(world_cfg.road.end_extension_m))
    for poly in scene.junction_polygons:
        cv2.fillPoly(raster.colour, [poly_px(poly)], col("junction"), cv2.LINE_AA, shift=3)
        cv2.fillPoly(raster.drivable, [poly_px(poly)], 1, shift=3)
        cv2.fillPoly(raster.route_lanes, [poly_px(poly)], 1, shift=3)
    for sl, polyline in zip(scene.lanes, polylines):
        half = sl.lane.width / 2.0
        strip = poly_px(_strip_polygon(polyline, half))
        cv2.fillPoly(raster.colour, [strip], col("road"), cv2.LINE_AA, shift=3)
        cv2.fillPoly(raster.drivable, [strip], 1, shift=3)
        if sl.definition.on_route_road:
            cv2.fillPoly(raster.route_lanes, [poly_px(_strip_polygon(polyline, half + tol))], 1, shift=3)
    thickness = max(1, int(round(float(camera_cfg.marking_width_m) * ppm)))
    for sl, polyline in zip(scene.lanes, polylines):
        half = sl.lane.width / 2.0
        for side, offset in (("left", -half), ("right", half)):
            kind = getattr(sl.definition, side)
            if kind == "none":
                continue
            border = _border(polyline, offset)
            if kind == "dashed":
                lines = _dashes(border, float(camera_cfg.dash_length_m), float(camera_cfg.dash_gap_m))
                colour = col("marking")
            else:
                lines = [border]
                colour = col("centre_marking" if kind == "centre" else "marking")
            cv2.polylines(raster.colour, [poly_px(p) for p in lines], False, colour, thickness, cv2.LINE_AA, shift=3)
    return raster


@dataclass
class LaneDirections:
    """Per raster pixel, the unit direction (x, y; world frame) of the lane drawn there (0 off every lane) and
    the junction surfaces: which road surface runs the car's way (:meth:`own_direction`)."""

    raster: MapRaster
    dx: np.ndarray  # H x W float32
    dy: np.ndarray  # H x W float32
    junction: np.ndarray  # H x W uint8

    @classmethod
    def build(cls, scene: Scene, raster: MapRaster) -> LaneDirections:
        """Each lane segment's strip (the lane's width) filled with the segment's direction; where two lanes of one
        direction meet, either is right; lanes of opposite directions meet only at their shared edge."""
        shape = raster.drivable.shape
        dx, dy, junction = np.zeros(shape, np.float32), np.zeros(shape, np.float32), np.zeros(shape, np.uint8)

        def poly_px(points):
            return np.round(raster.to_px(points) * 8).astype(np.int32)  # 3 fractional bits, as build_raster

        for poly in scene.junction_polygons:
            cv2.fillPoly(junction, [poly_px(poly)], 1, shift=3)
        for sl in scene.lanes:
            line, half = sl.polyline, sl.lane.width / 2.0
            step = np.diff(line, axis=0)
            length = np.linalg.norm(step, axis=1)
            for a, b, d, n in zip(line[:-1], line[1:], step, length):
                if n < 1e-6:
                    continue
                u = d / n
                normal = np.array([-u[1], u[0]]) * half
                quad = [poly_px(np.stack([a + normal, b + normal, b - normal, a - normal]))]
                cv2.fillPoly(dx, quad, float(u[0]), shift=3)
                cv2.fillPoly(dy, quad, float(u[1]), shift=3)
        return cls(raster, dx, dy, junction)

    def own_direction(self, points: np.ndarray, heading: float) -> np.ndarray:
        """Bool per world point [N, 2]: on a junction surface, or on a lane running within 90° of ``heading``
        (rad, the world's convention) — the oncoming lanes and everything off the road are False."""
        points = np.atleast_2d(points)
        along = self.raster.lookup(self.dx, points) * np.cos(heading) + self.raster.lookup(self.dy, points) * np.sin(heading)
        return (self.raster.lookup(self.junction, points) > 0) | (along > 0.0)


def ego_grid(raster: MapRaster, mask: np.ndarray, position, heading: float, lo, hi, cells: int) -> np.ndarray:
    """``mask`` sampled at the centres of a ``cells`` x ``cells`` grid in the ego frame of a car at ``position``
    (world, y-down) heading ``heading`` (rad, the world's convention): uint8 [cells, cells], row i = x forward from
    ``lo[0]``, column j = y left from ``lo[1]`` (the recorder's ``road_bev``, what model.drivable_head learns)."""
    world = ego_points_to_world(position, heading, grid_centres(lo, hi, cells))
    return raster.lookup(mask, world.reshape(-1, 2)).reshape(cells, cells).astype(np.uint8)


def ego_points_to_world(position, heading: float, points: np.ndarray) -> np.ndarray:
    """Ego-frame points [..., 2] (x forward, y left) of a car at ``position`` heading ``heading`` -> the world frame
    (y-down: ego x forward = (cos h, sin h), ego y left = (sin h, -cos h))."""
    points = np.asarray(points, np.float64)
    c, s = np.cos(heading), np.sin(heading)
    x, y = points[..., 0], points[..., 1]
    return np.stack([position[0] + x * c + y * s, position[1] + x * s - y * c], axis=-1)
