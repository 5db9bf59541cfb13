"""A route's road network: pieces chained end to end, as a highway-env ``RoadNetwork`` plus the ego route.

The world frame is highway-env's (x right, y down on screen, heading clockwise on screen), which seen from above has
CARLA's handedness, so CARLA world (x, y, yaw) = highway-env (x, y, heading) with no conversion (see
docs/embedded_world.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from highway_env.road.lane import AbstractLane
from highway_env.road.road import RoadNetwork

from lad_drive.errors import ConfigError
from lad_drive.sim.lights import TrafficLight
from lad_drive.sim.pieces import (
    LaneDef,
    Manoeuvre,
    Piece,
    intersection_piece,
    roundabout_piece,
    sample_lane,
    straight_piece,
    tjunction_piece,
)
from lad_drive.sim.types import ModuleSpec, RouteSpec

PIECE_KINDS = ("straight", "intersection", "tjunction", "roundabout")


def compose_pose(pose: tuple[float, float, float], local: tuple[float, float, float]) -> tuple[float, float, float]:
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    return (x + c * local[0] - s * local[1], y + s * local[0] + c * local[1], th + local[2])


def transform_points(points: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    p = np.asarray(points, dtype=np.float64)
    return np.stack([x + c * p[..., 0] - s * p[..., 1], y + s * p[..., 0] + c * p[..., 1]], axis=-1)


def build_piece(index: int, module: ModuleSpec, road, entry: str | None = None) -> Piece:
    """Instantiate one road piece of a route spec in its local frame; ``entry`` = the previous piece's exit node."""
    prefix = f"p{index}"
    entry = entry or f"{prefix}_start"
    p = module.params
    if module.kind == "straight":
        return straight_piece(prefix, entry, f"{prefix}_end", road, float(p["length"]), int(p["lanes"]),
                              int(p["lane_in"]), int(p["lane_out"]), float(p.get("change_at", 0.0)))
    if module.kind == "intersection":
        return intersection_piece(prefix, entry, road, str(p["turn"]), bool(p.get("lights", False)))
    if module.kind == "tjunction":
        return tjunction_piece(prefix, entry, road, str(p["turn"]))
    if module.kind == "roundabout":
        return roundabout_piece(prefix, entry, road, int(p["exit"]))
    raise ConfigError(f"unknown road piece {module.kind!r}; known: {PIECE_KINDS}")


class IndexedRoadNetwork(RoadNetwork):
    """highway-env's network with a bounding-box prefilter for the closest-lane query.

    Every vehicle asks for its closest lane after each physics step; the stock query scans every lane of the
    network, which made it the world's largest cost. Only lanes whose (padded) box contains the point are scored.
    """

    PAD_M = 6.0

    def freeze(self) -> None:
        self._indices, boxes = [], []
        for _from, to_dict in self.graph.items():
            for _to, lanes in to_dict.items():
                for _id, lane in enumerate(lanes):
                    n = max(2, int(lane.length // 2.0) + 2)
                    pts = np.array([lane.position(float(v), 0.0) for v in np.linspace(0.0, lane.length, n)])
                    self._indices.append((_from, _to, _id))
                    boxes.append([*(pts.min(0) - self.PAD_M), *(pts.max(0) + self.PAD_M)])
        self._boxes = np.array(boxes)

    def get_closest_lane_index(self, position: np.ndarray, heading: float | None = None):
        boxes = getattr(self, "_boxes", None)
        if boxes is None:
            return super().get_closest_lane_index(position, heading)
        x, y = float(position[0]), float(position[1])
        hits = np.flatnonzero((boxes[:, 0] <= x) & (x <= boxes[:, 2]) & (boxes[:, 1] <= y) & (y <= boxes[:, 3]))
        if len(hits) == 0:
            return super().get_closest_lane_index(position, heading)
        best = min(hits, key=lambda i: self.get_lane(self._indices[i]).distance_with_heading(position, heading))
        return self._indices[best]


@dataclass
class SceneLane:
    definition: LaneDef
    lane: AbstractLane
    index: tuple[str, str, int]
    polyline: np.ndarray  # [M, 2] world centreline


@dataclass
class RoutePath:
    """The ego's route: a dense polyline with arc length, heading, RoadOption and junction flag per point."""

    points: np.ndarray
    s: np.ndarray
    heading: np.ndarray
    options: np.ndarray
    junction: np.ndarray

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def at(self, s: float) -> int:
        """Index of the route point at arc length ``s`` (clamped)."""
        return min(int(np.searchsorted(self.s, s)), len(self.s) - 1)  # several calls per tick: no np.clip

    def indices(self, s: np.ndarray) -> np.ndarray:
        """:meth:`at` of every arc length in ``s``."""
        return np.minimum(np.searchsorted(self.s, np.asarray(s, dtype=np.float64)), len(self.s) - 1)

    def left_offset(self, position, index: int) -> float:
        """Signed distance (m) of a world point from route point ``index`` across the route's heading, + = left
        of the driving direction. The world is y-down, so the driver's left is (sin h, −cos h), not (−sin h, cos h)."""
        d = np.asarray(position, dtype=np.float64)[:2] - self.points[index]
        h = float(self.heading[index])
        return float(math.sin(h) * d[0] - math.cos(h) * d[1])

    def project(self, position: np.ndarray, s_hint: float, window: float) -> tuple[float, float]:
        """(arc length, distance) of the closest route point within ``window`` m of ``s_hint``."""
        lo, hi = np.searchsorted(self.s, [s_hint - window, s_hint + window])
        hi = max(hi, lo + 1)
        d = np.linalg.norm(self.points[lo:hi] - np.asarray(position)[None, :2], axis=1)
        i = int(np.argmin(d))
        return float(self.s[lo + i]), float(d[i])


@dataclass
class Scene:
    spec: RouteSpec
    network: RoadNetwork
    lanes: list[SceneLane]
    route: RoutePath
    manoeuvres: list[Manoeuvre]  # in route arc length
    junction_polygons: list[np.ndarray] = field(default_factory=list)
    barriers: list[np.ndarray] = field(default_factory=list)  # road-edge polylines (world)
    terminating: set = field(default_factory=set)  # lane indices that end where no lane continues
    lights: list = field(default_factory=list)  # lights.TrafficLight, world frame

    def find_terminating_lanes(self, tolerance_m: float = 0.5) -> None:
        """Lanes whose end meets no following lane's start (a lane drop): traffic must leave them there."""
        graph = self.network.graph
        for sl in self.lanes:
            nexts = graph.get(sl.index[1], {})
            if not nexts:
                continue
            end = sl.lane.position(sl.lane.length, 0.0)
            starts = [lane.position(0.0, 0.0) for lanes in nexts.values() for lane in lanes]
            if min(float(np.linalg.norm(end - p)) for p in starts) > tolerance_m:
                self.terminating.add(sl.index)

    def bounds(self, margin: float) -> tuple[float, float, float, float]:
        pts = np.concatenate([sl.polyline for sl in self.lanes])
        return (float(pts[:, 0].min() - margin), float(pts[:, 1].min() - margin),
                float(pts[:, 0].max() + margin), float(pts[:, 1].max() + margin))


def _border(polyline: np.ndarray, offset: float) -> np.ndarray:
    """Polyline shifted by ``offset`` to the right of its direction (highway-env lateral convention)."""
    d = np.gradient(polyline, axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    right = np.stack([-d[:, 1], d[:, 0]], axis=1)
    return polyline + offset * right


def build_scene(spec: RouteSpec, road) -> Scene:
    """Chain the pieces of ``spec`` into one network and route (deterministic in the spec)."""
    network = IndexedRoadNetwork()
    lanes: list[SceneLane] = []
    route_parts, opt_parts, junc_parts = [], [], []
    manoeuvres: list[Manoeuvre] = []
    junction_polygons, barriers = [], []
    lights: list[TrafficLight] = []
    pose = (0.0, 0.0, 0.0)
    s_offset = 0.0
    spacing = float(road.sample_spacing_m)
    entry = None
    for k, module in enumerate(spec.modules):
        piece = build_piece(k, module, road, entry)
        entry = piece.exit_node
        for lane_def in piece.lanes:
            lane = lane_def.build(pose, float(road.speed_limit_mps))
            network.add_lane(lane_def.start_node, lane_def.end_node, lane)
            index = (lane_def.start_node, lane_def.end_node, len(network.graph[lane_def.start_node][lane_def.end_node]) - 1)
            lanes.append(SceneLane(lane_def, lane, index, sample_lane(lane, spacing)))
            if lane_def.right == "solid":
                barriers.append(_border(lanes[-1].polyline, lane.width / 2.0))
            if lane_def.left == "solid":
                barriers.append(_border(lanes[-1].polyline, -lane.width / 2.0))
        pts = transform_points(piece.route_points, pose)
        if route_parts:
            pts, opts, junc = pts[1:], piece.route_options[1:], piece.route_junction[1:]
        else:
            opts, junc = piece.route_options, piece.route_junction
        local_s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(piece.route_points, axis=0), axis=1))])
        m = piece.manoeuvre
        manoeuvres.append(Manoeuvre(m.kind, m.option, s_offset + m.start_s, s_offset + m.end_s))
        s_offset += float(local_s[-1])
        route_parts.append(pts)
        opt_parts.append(opts)
        junc_parts.append(junc)
        for light in piece.lights:
            index = (light["start_node"], light["end_node"], 0)
            on_route = light["arm"] == 180
            lights.append(TrafficLight(
                light_id=5000 + 10 * k + len([x for x in lights if x.junction == k]), junction=k, group=light["group"],
                stop_xy=transform_points(np.array(light["stop"]), pose), heading=float(light["heading"] + pose[2]),
                lane_index=index, lane_width=float(light["width"]),
                route_s=(s_offset - float(local_s[-1]) + m.start_s) if on_route else None))
        junction_polygons += [transform_points(p, pose) for p in piece.junction_polygons]
        barriers += [transform_points(p, pose) for p in piece.barriers]
        pose = compose_pose(pose, piece.exit_pose)
    points = np.concatenate(route_parts)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    network.freeze()
    d = np.gradient(points, axis=0)
    heading = np.arctan2(d[:, 1], d[:, 0])
    route = RoutePath(points, s, heading, np.concatenate(opt_parts), np.concatenate(junc_parts))
    scene = Scene(spec, network, lanes, route, manoeuvres, junction_polygons, barriers, lights=lights)
    scene.find_terminating_lanes()
    return scene


def piece_footprint(piece: Piece, pose: tuple[float, float, float], cell: float) -> set[tuple[int, int]]:
    """Grid cells covered by a piece's lanes (used to reject routes that would drive over themselves)."""
    cells = set()
    for lane_def in piece.lanes:
        pts = sample_lane(lane_def.build(pose), cell / 2.0)
        cells |= {(int(math.floor(x / cell)), int(math.floor(y / cell))) for x, y in pts}
    return cells
