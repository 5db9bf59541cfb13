"""Build the shard members of one clip from a route's files (the per-clip half of ``lad-data pack``).

Per-sample members (see docs/data.md): ``meta.json``; per-clip arrays ``waypoints.npy`` ... ``light_state.npy``;
per frame i (3 digits) ``rgb_<view>_<i>.jpg``, ``lidar_<i>.npy`` (float16, unpadded), ``actors_<i>.npy`` and,
for GraphPilot, ``scene_graph_<i>.json|txt``. Camera JPEGs are written in BGR memory order by OpenCV, i.e.
they are ordinary JPEGs; the reader returns RGB.
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass

import cv2
import numpy as np

from data_tools.actors import actors_to_ego, light_state
from data_tools.clips import ClipSpec
from data_tools.labeling import LabelingConfig, gt_command_labels, lateral_labels, longitudinal_labels
from data_tools.lmdrive_source import RouteFiles, SourceError, frame_file
from lad_drive.constants import (
    CAMERA_VIEWS,
    ROAD_BEV_CELLS,
    ROUTE_AHEAD_M,
    SOURCE_FRAME_RATE_HZ,
    WAYPOINT_FRAME_OFFSETS,
)
from lad_drive.data.frames import gps_to_carla_world, gps_to_ego, relative_yaw
from lad_drive.data.sensors import CameraSizes, merge_lidar, prepare_rgb_full
from lad_drive.data.shards import npy_bytes

SCHEMA = "lad-drive-clip/1"
REQUIRED_KEYS = ("gps_x", "gps_y", "theta", "speed", "x_command", "y_command")
PER_CLIP_ARRAYS = (
    "waypoints", "waypoint_mask", "lateral_action", "longitudinal_action", "gt_command", "is_junction",
    "speed", "yaw", "yaw_rate", "target_point", "light_state", "junction_distance", "route_ahead",
)
_JPEG_SOI, _JPEG_EOI = b"\xff\xd8", b"\xff\xd9"


class SkipClip(Exception):
    """This clip cannot be built; ``reason`` is the manifest's skip reason code."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


@dataclass(frozen=True)
class SampleOptions:
    cameras: CameraSizes
    jpeg_quality: int = 90
    ego_half_extent_m: float = 1.2
    label_source: str = "geometric"


def _float(m: dict, key: str) -> float:
    value = m.get(key)
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


class RouteArrays:
    """Per-frame scalars of a whole route, NaN where a measurement is missing or not a number."""

    def __init__(self, measurements: list[dict], labeling: LabelingConfig):
        self.measurements = measurements
        n = len(measurements)
        self.n = n
        self.missing: list[set[str]] = [set(REQUIRED_KEYS) - set(m) for m in measurements]
        self.gps = np.array([[_float(m, "gps_x"), _float(m, "gps_y")] for m in measurements]).reshape(n, 2)
        self.theta = np.array([_float(m, "theta") for m in measurements])
        self.speed = np.array([_float(m, "speed") for m in measurements])
        self.command_point = np.array([[_float(m, "x_command"), _float(m, "y_command")] for m in measurements])
        self.command_point = self.command_point.reshape(n, 2)
        self.is_junction = np.array([bool(m.get("is_junction", False)) for m in measurements], dtype=bool)
        self.gt_command = np.array([_road_option(m.get("gt_command")) for m in measurements], dtype=np.int64)
        self.junction_distance = distance_to_next_junction(self.gps, self.is_junction)
        # On-policy drives (lad_drive/eval/on_policy.py): ticks the learner drove, not the expert.
        self.perturbed = np.array([bool(m.get("perturbed", False)) for m in measurements], dtype=bool)
        self.geometric = lateral_labels(self.gps, self.theta, self.is_junction, labeling)
        self.longitudinal = longitudinal_labels(self.speed, labeling)

    def check_frames(self, frames: list[int]) -> None:
        """Every frame a clip uses (clip frames and waypoint futures) must have finite required values."""
        for t in frames:
            if self.missing[t]:
                raise SkipClip("missing_measurement_keys", f"frame {t}: {sorted(self.missing[t])}")
            values = (*self.gps[t], self.theta[t], self.speed[t], *self.command_point[t])
            if not all(math.isfinite(v) for v in values):
                raise SkipClip("nan_measurement", f"frame {t}: non-finite position/heading/speed/target")


def distance_to_next_junction(gps: np.ndarray, is_junction: np.ndarray) -> np.ndarray:
    """Metres travelled along the driven path from each frame to the next junction frame (0 inside a junction,
    inf when no junction follows): where the manoeuvre is, for the perception targets and the evaluation."""
    step = np.linalg.norm(np.diff(np.asarray(gps, dtype=np.float64), axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(np.where(np.isfinite(step), step, 0.0))])
    next_s = np.full(len(s), np.inf)
    frames = np.flatnonzero(is_junction)
    if len(frames):
        upcoming = np.searchsorted(frames, np.arange(len(s)), side="left")
        has = upcoming < len(frames)
        next_s[has] = s[frames[upcoming[has]]]
    return next_s - s


def perturbation_shaped(perturbed: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """``[T, NUM_WAYPOINTS]``: waypoint k of frame t is shaped by the learner when a ``perturbed`` (learner-driven)
    tick lies in [t, t + offset_k), i.e. while the car moved from frame t to that waypoint. Those waypoints (and
    the frame's lateral label) are not the expert's intent and carry no supervision."""
    perturbed = np.asarray(perturbed, dtype=bool)
    frames = np.asarray(frames, dtype=np.int64)
    count = np.concatenate([[0], np.cumsum(perturbed)])
    ends = np.minimum(frames[:, None] + np.asarray(WAYPOINT_FRAME_OFFSETS)[None], len(perturbed))
    return (count[ends] - count[np.minimum(frames, len(perturbed))][:, None]) > 0


def _road_bev(route: RouteFiles, frames) -> np.ndarray | None:
    """uint8 [T, ROAD_BEV_CELLS, ROAD_BEV_CELLS]: the clip frames' drivable-area grids (``road_bev/%04d.png``, the
    embedded world's), or None when the route lacks any of them (LMDrive's own data has none)."""
    names = [frame_file("road_bev", t, "png") for t in frames]
    if not all(route.exists(name) for name in names):
        return None
    grids = [cv2.imdecode(np.frombuffer(route.read(name), np.uint8), cv2.IMREAD_UNCHANGED) for name in names]
    if any(g is None or g.shape != (ROAD_BEV_CELLS, ROAD_BEV_CELLS) for g in grids):
        raise SkipClip("bad_road_bev", f"{route.name}: a road_bev grid is not a {ROAD_BEV_CELLS}² PNG")
    return np.stack(grids).astype(np.uint8)


def route_ahead(measurement: dict, gps: np.ndarray, theta: float) -> np.ndarray:
    """``[len(ROUTE_AHEAD_M), 2]``: the planned route (``future_waypoints``, GNSS) at ``ROUTE_AHEAD_M`` metres
    along it, in the frame's ego frame — the lane layout the car is in (its first point's ``y`` is minus the
    car's offset from the lane centre). NaN where the measurement has no plan or the plan is shorter."""
    out = np.full((len(ROUTE_AHEAD_M), 2), np.nan)
    plan = measurement.get("future_waypoints")
    try:
        points = np.asarray([[float(p[0]), float(p[1])] for p in plan or []], dtype=np.float64).reshape(-1, 2)
    except (TypeError, ValueError, IndexError):
        return out
    if len(points) < 2 or not np.all(np.isfinite(points)):
        return out
    ego = np.asarray(gps_to_ego(points, gps, theta), dtype=np.float64).reshape(-1, 2)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    for i, d in enumerate(ROUTE_AHEAD_M):
        if d <= s[-1]:
            out[i] = [np.interp(d, s, ego[:, 0]), np.interp(d, s, ego[:, 1])]
    return out


def _road_option(value) -> int:
    try:
        v = int(value)
    except (TypeError, ValueError):
        return -1
    return v if 1 <= v <= 6 else -1


def _decode_rgb_full(route: RouteFiles, frame: int) -> np.ndarray:
    rel = frame_file("rgb_full", frame, "jpg")
    try:
        data = route.read(rel)
    except SourceError as exc:
        raise SkipClip(exc.reason, exc.detail) from exc
    if not data.startswith(_JPEG_SOI) or not data.rstrip(b"\0").endswith(_JPEG_EOI):
        raise SkipClip("corrupt_jpeg", f"{route.name}/{rel}: not a complete JPEG")
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if image is None or image.shape[0] % 4:
        raise SkipClip("corrupt_jpeg", f"{route.name}/{rel}: undecodable or not a 4-view stack")
    return image


def _load_lidar(route: RouteFiles, folder: str, frame: int) -> np.ndarray:
    rel = frame_file(folder, frame, "npy")
    try:
        data = route.read(rel)
    except SourceError as exc:
        raise SkipClip(exc.reason, exc.detail) from exc
    try:
        points = np.load(io.BytesIO(data), allow_pickle=False)
    except (ValueError, EOFError, OSError) as exc:
        raise SkipClip("corrupt_lidar", f"{route.name}/{rel}: {exc}") from exc
    if points.ndim != 2 or points.shape[1] < 4:
        raise SkipClip("corrupt_lidar", f"{route.name}/{rel}: shape {points.shape}, expected (N, 4)")
    return points[:, :4]


def _frame_extras(route: RouteFiles, arrays: RouteArrays, frame: int) -> tuple[dict | None, bool]:
    """actors_data of a frame (measurements_full first, then the measurements_all entry) and whether found."""
    rel = frame_file("measurements_full", frame, "json")
    if route.exists(rel):
        try:
            full = json.loads(route.read(rel))
            if isinstance(full, dict) and isinstance(full.get("actors_data"), dict):
                return full["actors_data"], True
        except (json.JSONDecodeError, UnicodeDecodeError):
            pass
    actors = arrays.measurements[frame].get("actors_data")
    return (actors, True) if isinstance(actors, dict) else (None, False)


def _scene_graph(route: RouteFiles, frame: int) -> tuple[str, bytes] | None:
    for ext in ("json", "txt"):
        rel = frame_file("scene_graph", frame, ext)
        if route.exists(rel):
            return ext, route.read(rel)
    return None


def build_sample(clip: ClipSpec, route: RouteFiles, arrays: RouteArrays, opts: SampleOptions) -> tuple[dict, dict]:
    """(members {ext: bytes}, notes) for one clip; raises ``SkipClip`` with a reason when impossible."""
    n = arrays.n
    frames = clip.frames
    if n == 0:
        raise SkipClip("empty_route", f"{route.name} has no frames")
    if frames[-1] >= n:
        raise SkipClip("route_shorter_than_clip", f"clip needs frame {frames[-1]}, route has {n}")
    futures = np.minimum(np.asarray(frames)[:, None] + np.asarray(WAYPOINT_FRAME_OFFSETS)[None], n - 1)
    neighbours = {max(t - 1, 0) for t in frames} | {min(t + 1, n - 1) for t in frames}  # for yaw_rate
    arrays.check_frames(sorted(set(frames) | set(futures.reshape(-1).tolist()) | neighbours))

    T = len(frames)
    idx = np.asarray(frames)
    waypoints = np.stack([gps_to_ego(arrays.gps[futures[i]], arrays.gps[t], arrays.theta[t]) for i, t in enumerate(frames)])
    mask = (idx[:, None] + np.asarray(WAYPOINT_FRAME_OFFSETS)[None]) <= n - 1
    target = np.stack([gps_to_ego(arrays.command_point[t], arrays.gps[t], arrays.theta[t]) for t in frames])
    yaw = np.asarray(relative_yaw(arrays.theta[idx], arrays.theta[idx[0]])).reshape(T)
    prev, nxt = np.maximum(idx - 1, 0), np.minimum(idx + 1, n - 1)
    yaw_rate = np.asarray(relative_yaw(arrays.theta[nxt], arrays.theta[prev])).reshape(T)
    yaw_rate = yaw_rate / np.maximum(nxt - prev, 1) * SOURCE_FRAME_RATE_HZ
    if opts.label_source == "gt_command":
        lateral = gt_command_labels(arrays.gt_command[idx])
    else:
        lateral = arrays.geometric[idx]
    shaped = perturbation_shaped(arrays.perturbed, idx)
    mask &= ~shaped
    lateral = np.where(shaped.any(axis=1), -1, lateral)

    members: dict[str, bytes] = {}
    lights = np.full(T, -1, dtype=np.int64)
    frames_without_actors = 0
    lidar_points = 0
    encode = [cv2.IMWRITE_JPEG_QUALITY, int(opts.jpeg_quality)]
    for i, t in enumerate(frames):
        views = prepare_rgb_full(_decode_rgb_full(route, t), opts.cameras)
        for view in CAMERA_VIEWS:
            ok, buf = cv2.imencode(".jpg", views[view], encode)
            if not ok:
                raise SkipClip("jpeg_encode_failed", f"{route.name} frame {t} view {view}")
            members[f"rgb_{view}_{i:03d}.jpg"] = buf.tobytes()
        odd = _load_lidar(route, "lidar_odd", t - 1) if t > 0 else None
        points = merge_lidar(_load_lidar(route, "lidar", t), odd, opts.ego_half_extent_m)
        lidar_points += len(points)
        members[f"lidar_{i:03d}.npy"] = npy_bytes(points.astype(np.float16))
        actors_data, found = _frame_extras(route, arrays, t)
        frames_without_actors += not found
        m = arrays.measurements[t]
        ego_world = (_float(m, "x"), _float(m, "y"))
        if not all(math.isfinite(v) for v in ego_world):
            ego_world = tuple(float(v) for v in gps_to_carla_world(*arrays.gps[t]))
        members[f"actors_{i:03d}.npy"] = npy_bytes(actors_to_ego(actors_data, ego_world, arrays.theta[t]))
        lights[i] = light_state(actors_data, m.get("affected_light_id"))
        graph = _scene_graph(route, t)
        if graph is not None:
            members[f"scene_graph_{i:03d}.{graph[0]}"] = graph[1]

    per_clip = {
        "waypoints": waypoints.astype(np.float32),
        "waypoint_mask": mask.astype(bool),
        "lateral_action": lateral.astype(np.int64),
        "longitudinal_action": arrays.longitudinal[idx].astype(np.int64),
        "gt_command": arrays.gt_command[idx].astype(np.int64),
        "is_junction": arrays.is_junction[idx].astype(bool),
        "speed": arrays.speed[idx].astype(np.float32),
        "yaw": yaw.astype(np.float32),
        "yaw_rate": yaw_rate.astype(np.float32),
        "target_point": target.astype(np.float32),
        "light_state": lights,
        "junction_distance": arrays.junction_distance[idx].astype(np.float32),
        "route_ahead": np.stack([route_ahead(arrays.measurements[t], arrays.gps[t], arrays.theta[t])
                                 for t in frames]).astype(np.float32),
    }
    road_bev = _road_bev(route, frames)
    meta = {
        "schema": SCHEMA,
        "route": clip.route,
        "town": clip.town,
        "weather": clip.weather,
        "split": clip.split,
        "frame_ids": [int(f) for f in frames],
        "instruction": clip.instruction,
        "instruction_id": clip.instruction_id,
        "instruction_rule": clip.instruction_rule,
        "instruction_args": clip.instruction_args,
        "notice": clip.notice,
        "label_source": opts.label_source,
        "navigation_line": clip.line,
        "num_frames": T,
    }
    ordered = {"meta.json": json.dumps(meta, sort_keys=True).encode()}
    ordered.update({f"{name}.npy": npy_bytes(per_clip[name]) for name in PER_CLIP_ARRAYS})
    if road_bev is not None:
        ordered["road_bev.npy"] = npy_bytes(road_bev)
    ordered.update(members)
    notes = {"frames": T, "frames_without_actors": frames_without_actors, "lidar_points": lidar_points}
    return ordered, notes
