"""Small LMDrive-layout routes with *known* trajectories: the fixtures of the data tests and a CPU demo dataset.

Each route drives one clear manoeuvre at constant speed (turn left/right at a junction, straight through a
junction, lane change left/right, lane follow with a gentle curve) from a seeded random start pose, and is
written exactly as the LMDrive collection stores it: ``rgb_full/`` (4 stacked views), ``lidar/`` +
``lidar_odd/`` (float16, raw sensor frame), ``measurements_full/`` (with ``actors_data``),
``measurements_all.json``, optional ``scene_graph/``, plus the root side files. World poses go through the
inverse functions of ``lad_drive.data.frames``, so the packer's forward conversions are tested end to end.
"""

from __future__ import annotations

import io
import json
import math
import shutil
import tarfile
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import zstandard

from lad_drive.constants import SOURCE_FRAME_RATE_HZ
from lad_drive.data.frames import carla_world_to_gps, carla_yaw_to_compass, ego_to_lmdrive_lidar

MANEUVERS: tuple[str, ...] = (
    "turn_left",
    "turn_right",
    "straight_junction",
    "lane_change_left",
    "lane_change_right",
    "lane_follow",
    "stop_and_go",
)
TOWNS: tuple[int, ...] = (1, 2, 3, 4, 5, 6, 7, 10)
# Weathers cycle so that a handful of routes already contains LMDrive's validation weathers (12, 13, 20).
WEATHERS: tuple[int, ...] = (1, 12, 3, 14, 5, 20, 7, 13)

# RoadOption values (CARLA) written as command / gt_command.
_RO = {"LEFT": 1, "RIGHT": 2, "STRAIGHT": 3, "LANEFOLLOW": 4, "CHANGELANELEFT": 5, "CHANGELANERIGHT": 6}

# Instruction ids (plain, "-dis") per manoeuvre: Turn-02-L/R/S, Follow-01-L/R, Follow-02-s1.
_INSTRUCTIONS = {
    "turn_left": (4, 7, "Turn-02-L"),
    "turn_right": (5, 8, "Turn-02-R"),
    "straight_junction": (6, 9, "Turn-02-S"),
    "lane_change_left": (34, 36, "Follow-01-L"),
    "lane_change_right": (35, 37, "Follow-01-R"),
    "lane_follow": (38, 40, "Follow-02-s1"),
    "stop_and_go": (62, 62, "Other-03"),
}
_LEAD_IN_INSTRUCTION = (38, "Follow-02-s1")

VIEW_COLOURS_BGR = {"front": (40, 120, 200), "left": (60, 170, 60), "right": (170, 60, 60), "rear": (120, 120, 120)}


@dataclass(frozen=True)
class Segment:
    """A piece of path. ``kind``: straight, arc (signed angle, CCW +), lane_change (signed offset, left +)."""

    kind: str
    length: float
    angle: float = 0.0
    offset: float = 0.0
    junction: bool = False
    road_option: int = _RO["LANEFOLLOW"]


@dataclass
class GeneratedRoute:
    """What a test needs to know about a generated route (the truth the packer must reproduce)."""

    name: str
    path: Path
    maneuver: str
    town: int
    weather: int
    speed: float
    num_frames: int
    maneuver_start_frame: int
    maneuver_end_frame: int
    segments: list[Segment]
    navigation: list[dict] = field(default_factory=list)
    notices: list[dict] = field(default_factory=list)
    gps: np.ndarray | None = None  # (n, 2) GNSS metres per frame
    theta: np.ndarray | None = None  # (n,) compass per frame


def maneuver_segments(maneuver: str, lead_in_m: float = 35.0, tail_m: float = 45.0) -> list[Segment]:
    """The segment list of a manoeuvre; junction geometry is typical for CARLA towns (radius 10 m / 7 m)."""
    lead = Segment("straight", lead_in_m)
    tail = Segment("straight", tail_m)
    if maneuver == "turn_left":
        approach = Segment("straight", 8.0, road_option=_RO["LEFT"])
        core = Segment("arc", 10.0 * math.pi / 2, angle=math.pi / 2, junction=True, road_option=_RO["LEFT"])
        return [lead, approach, core, tail]
    if maneuver == "turn_right":
        approach = Segment("straight", 8.0, road_option=_RO["RIGHT"])
        core = Segment("arc", 7.0 * math.pi / 2, angle=-math.pi / 2, junction=True, road_option=_RO["RIGHT"])
        return [lead, approach, core, tail]
    if maneuver == "straight_junction":
        approach = Segment("straight", 8.0, road_option=_RO["STRAIGHT"])
        core = Segment("straight", 20.0, junction=True, road_option=_RO["STRAIGHT"])
        return [lead, approach, core, tail]
    if maneuver in ("lane_change_left", "lane_change_right"):
        sign = 1.0 if maneuver.endswith("left") else -1.0
        option = _RO["CHANGELANELEFT"] if sign > 0 else _RO["CHANGELANERIGHT"]
        return [lead, Segment("lane_change", 30.0, offset=3.5 * sign, road_option=option), tail]
    if maneuver == "stop_and_go":  # straight road; the speed profile stops on the core segment
        return [lead, Segment("straight", 25.0), tail]
    if maneuver == "lane_follow":
        return [lead, Segment("arc", 80.0 * math.radians(30.0), angle=math.radians(30.0)), tail]
    raise ValueError(f"unknown manoeuvre {maneuver!r}; known: {MANEUVERS}")


def _sample_path(segments: list[Segment], step: float = 0.05) -> dict[str, np.ndarray]:
    """Dense path in a local right-handed (east, north) frame starting at the origin heading east."""
    xs, ys, yaws, seg_idx = [0.0], [0.0], [0.0], [0]
    x = y = yaw = 0.0
    for i, seg in enumerate(segments):
        n = max(1, int(round(seg.length / step)))
        ds = seg.length / n
        base_x, base_y, base_yaw = x, y, yaw
        for k in range(1, n + 1):
            s = k * ds
            if seg.kind == "straight":
                x = base_x + s * math.cos(base_yaw)
                y = base_y + s * math.sin(base_yaw)
            elif seg.kind == "arc":
                radius = seg.length / seg.angle
                yaw = base_yaw + s / radius
                x = base_x + radius * (math.sin(yaw) - math.sin(base_yaw))
                y = base_y - radius * (math.cos(yaw) - math.cos(base_yaw))
            elif seg.kind == "lane_change":
                u = s / seg.length
                lateral = seg.offset * (1.0 - math.cos(math.pi * u)) / 2.0
                slope = seg.offset * math.pi / (2.0 * seg.length) * math.sin(math.pi * u)
                x = base_x + s * math.cos(base_yaw) - lateral * math.sin(base_yaw)
                y = base_y + s * math.sin(base_yaw) + lateral * math.cos(base_yaw)
                yaw = base_yaw + math.atan(slope)
            else:
                raise ValueError(f"unknown segment kind {seg.kind!r}")
            xs.append(x)
            ys.append(y)
            yaws.append(yaw)
            seg_idx.append(i)
        if seg.kind == "lane_change":
            yaw = base_yaw
    pts = np.stack([xs, ys], axis=1)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    return {"xy": pts, "yaw": np.asarray(yaws), "s": s, "segment": np.asarray(seg_idx)}


def _interp_path(path: dict[str, np.ndarray], s_query: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = np.clip(s_query, 0.0, path["s"][-1])
    x = np.interp(s, path["s"], path["xy"][:, 0])
    y = np.interp(s, path["s"], path["xy"][:, 1])
    yaw = np.interp(s, path["s"], np.unwrap(path["yaw"]))
    idx = np.searchsorted(path["s"], s, side="right") - 1
    return np.stack([x, y], axis=1), yaw, path["segment"][np.clip(idx, 0, len(path["segment"]) - 1)]


def _to_world(local_xy: np.ndarray, local_yaw: np.ndarray, origin: np.ndarray, heading: float):
    """Local ENU (CCW yaw) -> CARLA world (x east, y south, yaw clockwise)."""
    c, s = math.cos(heading), math.sin(heading)
    east = origin[0] + c * local_xy[..., 0] - s * local_xy[..., 1]
    north = origin[1] + s * local_xy[..., 0] + c * local_xy[..., 1]
    return east, -north, -(np.asarray(local_yaw) + heading)


_NOISE_CACHE: dict[tuple[int, int], np.ndarray] = {}


def _noise(h: int, w: int) -> np.ndarray:
    """A fixed grain texture per image size (drawn once; frames shift it) so large images stay cheap to make."""
    if (h, w) not in _NOISE_CACHE:
        grain = np.random.default_rng(h * 10007 + w).integers(0, 12, size=(2 * h, 2 * w, 1), dtype=np.uint8)
        _NOISE_CACHE[(h, w)] = np.repeat(grain, 3, axis=2)
    return _NOISE_CACHE[(h, w)]


def _render_rgb_full(frame: int, size_wh: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """Four cheap but distinguishable views stacked vertically (BGR): colour per view, horizon, frame stripe."""
    w, h = size_wh
    grain = _noise(h, w)
    views = []
    for view, colour in VIEW_COLOURS_BGR.items():
        img = np.empty((h, w, 3), np.uint8)
        img[:] = colour
        img[h // 2 :] = (70, 70, 70)  # road below the horizon
        stripe = (frame * 7) % max(1, w)
        img[h // 2 :, stripe : stripe + max(1, w // 40)] = (230, 230, 230)
        if view == "front":  # a bright square in the middle: visible in the zoomed rgb_center crop
            cy, cx, r = h // 2, w // 2, max(1, w // 50)
            img[cy - r : cy + r, cx - r : cx + r] = (0, 255, 255)
        dy, dx = (int(v) for v in rng.integers(0, [h, w]))
        views.append(cv2.add(img, grain[dy : dy + h, dx : dx + w]))
    return np.concatenate(views, axis=0)


# A fixed LiDAR landmark (ego frame, metres): the tests find it again after the merge and axis change.
LIDAR_LANDMARK_EGO = (10.0, 5.0, -1.0)


def _lidar_sweep(rng: np.random.Generator, num_points: int, half: int) -> np.ndarray:
    """Half a sweep in the raw LMDrive sensor frame: ring points (front half or rear half), ego points, landmark."""
    n = num_points
    angle = rng.uniform(-math.pi / 2, math.pi / 2, n) + (math.pi if half else 0.0)
    radius = rng.uniform(3.0, 40.0, n)
    ego = np.stack([radius * np.cos(angle), radius * np.sin(angle), rng.uniform(-2.4, 1.0, n), rng.uniform(0, 1, n)], 1)
    own = np.stack([rng.uniform(-1.0, 1.0, 16), rng.uniform(-1.0, 1.0, 16), np.full(16, -2.0), np.ones(16)], 1)
    parts = [ego, own]
    if not half:
        parts.append(np.array([[*LIDAR_LANDMARK_EGO, 1.0]]))
    return ego_to_lmdrive_lidar(np.concatenate(parts)).astype(np.float16)


def _jpeg(image: np.ndarray, quality: int = 90) -> bytes:
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()


def _npy(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    return buf.getvalue()


def _actors(path, origin, heading, s_now, light_id, light_state, speed):
    """actors_data in LMDrive's convention: loc/ori/vel in CARLA world, box = half extents, tpe 0/1/2."""
    actors = {}
    lead_xy, lead_yaw, _ = _interp_path(path, np.array([s_now + 15.0]))
    ex, ey, eyaw = _to_world(lead_xy, lead_yaw, origin, heading)
    actors["101"] = {
        "loc": [float(ex[0]), float(ey[0]), 0.0],
        "ori": [math.cos(eyaw[0]), math.sin(eyaw[0]), 0.0],
        "box": [2.2, 1.0, 0.8],
        "vel": [speed * math.cos(eyaw[0]), speed * math.sin(eyaw[0]), 0.0],
        "tpe": 0,
    }
    side_xy, side_yaw, _ = _interp_path(path, np.array([s_now + 8.0]))
    normal = np.array([-math.sin(side_yaw[0]), math.cos(side_yaw[0])])
    wx, wy, wyaw = _to_world(side_xy + 4.0 * normal, side_yaw, origin, heading)
    actors["202"] = {
        "loc": [float(wx[0]), float(wy[0]), 0.0],
        "ori": [math.cos(wyaw[0]), math.sin(wyaw[0]), 0.0],
        "box": [0.3, 0.3, 0.9],
        "vel": [0.0, 0.0, 0.0],
        "tpe": 1,
    }
    if light_id is not None:
        actors[str(light_id)] = {"loc": [0.0, 0.0, 0.0], "ori": [1.0, 0.0, 0.0], "box": [0.5, 0.5, 2.0],
                                 "vel": [0.0, 0.0, 0.0], "tpe": 2, "sta": int(light_state)}
    return actors


def _route_name(index: int, town: int, weather: int) -> str:
    return f"routes_town{town:02d}_short_w{weather}_{1 + index % 12:02d}_{index % 28 + 1:02d}_{index % 24:02d}_00_00"


def _speed_profile(maneuver: str, length: float, cruise: float, dt: float,
                   stop_at_m: float = 45.0, wait_s: float = 3.0, decel: float = 2.0, accel: float = 1.5):
    """Travelled distance and speed per frame: constant ``cruise``; ``stop_and_go`` brakes to a standstill at
    ``stop_at_m``, waits ``wait_s`` and accelerates back (known longitudinal manoeuvres)."""
    if maneuver != "stop_and_go":
        n = int(length / (cruise * dt)) + 1
        return np.arange(n) * cruise * dt, np.full(n, cruise)
    brake_from = stop_at_m - cruise**2 / (2 * decel)
    s_list, v_list = [0.0], [cruise]
    s, v, waited = 0.0, cruise, 0.0
    while s < length:
        if s < brake_from or (waited >= wait_s and v >= cruise):
            v = cruise
        elif waited < wait_s and s >= brake_from and v > 0.0:
            v = max(0.0, v - decel * dt)
        elif waited < wait_s:
            waited += dt
        else:
            v = min(cruise, v + accel * dt)
        s = min(length, s + v * dt)
        s_list.append(s)
        v_list.append(v)
    return np.asarray(s_list), np.asarray(v_list)


def route_kinematics(maneuver: str, rng: np.random.Generator, speed: float = 6.0) -> dict:
    """Per-frame truth of a manoeuvre at 10 Hz from a random start pose (no files written).

    Keys: ``gps`` (n, 2), ``theta`` (n,), ``world_xy``, ``world_yaw``, ``target_gps``, ``is_junction``,
    ``road_option``, ``s`` (travelled metres), ``maneuver_start_frame``/``maneuver_end_frame`` (first/last frame
    on the manoeuvre's core segment), plus the path and segments.
    """
    segments = maneuver_segments(maneuver)
    path = _sample_path(segments)
    dt = 1.0 / SOURCE_FRAME_RATE_HZ
    s_frames, speeds = _speed_profile(maneuver, path["s"][-1], speed, dt)
    n = len(s_frames)
    xy, yaw, seg = _interp_path(path, s_frames)
    origin = rng.uniform(-200.0, 200.0, size=2)
    heading = float(rng.uniform(-math.pi, math.pi))
    x_w, y_w, yaw_w = _to_world(xy, yaw, origin, heading)
    gps_x, gps_y = carla_world_to_gps(x_w, y_w)
    target_xy, target_yaw, _ = _interp_path(path, s_frames + 20.0)
    tx_w, ty_w, _ = _to_world(target_xy, target_yaw, origin, heading)
    core_index = 1 if maneuver in ("lane_change_left", "lane_change_right", "lane_follow", "stop_and_go") else 2
    in_core = np.nonzero(seg == core_index)[0]
    return {
        "segments": segments, "path": path, "num_frames": n, "s": s_frames, "origin": origin, "heading": heading,
        "local_xy": xy, "local_yaw": yaw,
        "gps": np.stack([gps_x, gps_y], axis=1), "theta": np.asarray(carla_yaw_to_compass(yaw_w)),
        "world_xy": np.stack([x_w, y_w], axis=1), "world_yaw": np.asarray(yaw_w),
        "target_gps": np.stack(carla_world_to_gps(tx_w, ty_w), axis=1),
        "is_junction": np.array([segments[i].junction for i in seg]),
        "road_option": np.array([segments[i].road_option for i in seg]),
        "maneuver_start_frame": int(in_core[0]), "maneuver_end_frame": int(in_core[-1]),
        "speed": speeds,
    }


def generate_route(
    root: Path,
    index: int,
    maneuver: str,
    rng: np.random.Generator,
    image_size: tuple[int, int] = (800, 600),
    lidar_points: int = 2000,
    speed: float = 6.0,
    scene_graph: bool = False,
    with_notice: bool = True,
) -> GeneratedRoute:
    """Write one route folder under ``root`` and return its truth."""
    town, weather = TOWNS[index % len(TOWNS)], WEATHERS[index % len(WEATHERS)]
    name = _route_name(index, town, weather)
    route_dir = root / name
    kin = route_kinematics(maneuver, rng, speed)
    segments, path, n, s_frames = kin["segments"], kin["path"], kin["num_frames"], kin["s"]
    origin, heading = kin["origin"], kin["heading"]
    gps_x, gps_y, theta = kin["gps"][:, 0], kin["gps"][:, 1], kin["theta"]
    x_w, y_w = kin["world_xy"][:, 0], kin["world_xy"][:, 1]
    target_gx, target_gy = kin["target_gps"][:, 0], kin["target_gps"][:, 1]
    man_start, man_end = kin["maneuver_start_frame"], kin["maneuver_end_frame"]
    is_junction, options = kin["is_junction"], kin["road_option"]
    # The junction (if any) has a traffic light, red until the car is 15 m before it, then green.
    junction_frames = np.nonzero(is_junction)[0]
    light_id = 9000 + index if len(junction_frames) else None
    junction_s = s_frames[junction_frames[0]] if len(junction_frames) else None

    for sub in ("rgb_full", "lidar", "lidar_odd", "measurements_full") + (("scene_graph",) if scene_graph else ()):
        (route_dir / sub).mkdir(parents=True, exist_ok=True)
    measurements = []
    for t in range(n):
        affected = None
        state = -1
        if light_id is not None and junction_s - 30.0 <= s_frames[t] <= junction_s:
            affected = light_id
            state = 0 if s_frames[t] < junction_s - 15.0 else 2
        m = {
            "gps_x": float(gps_x[t]), "gps_y": float(gps_y[t]), "x": float(x_w[t]), "y": float(y_w[t]),
            "theta": float(theta[t]), "speed": float(kin["speed"][t]), "target_speed": float(speed),
            "x_command": float(target_gx[t]), "y_command": float(target_gy[t]),
            "command": int(options[t]), "gt_command": int(options[t]), "is_junction": bool(is_junction[t]),
            "steer": 0.0, "throttle": 0.5, "brake": 0.0, "should_slow": False, "should_brake": False,
            "affected_light_id": affected, "weather_id": weather,
        }
        measurements.append(m)
        full = dict(m)
        full["actors_data"] = _actors(path, origin, heading, s_frames[t], affected, state, speed)
        full["stop_sign"] = None
        (route_dir / "measurements_full" / f"{t:04d}.json").write_text(json.dumps(full))
        (route_dir / "rgb_full" / f"{t:04d}.jpg").write_bytes(_jpeg(_render_rgb_full(t, image_size, rng)))
        (route_dir / "lidar" / f"{t:04d}.npy").write_bytes(_npy(_lidar_sweep(rng, lidar_points, 0)))
        (route_dir / "lidar_odd" / f"{t:04d}.npy").write_bytes(_npy(_lidar_sweep(rng, lidar_points, 1)))
        if scene_graph:
            graph = {"nodes": [{"id": "ego"}, {"id": "vehicle_101"}], "edges": [["ego", "behind", "vehicle_101"]],
                     "frame": t}
            (route_dir / "scene_graph" / f"{t:04d}.json").write_text(json.dumps(graph))
    (route_dir / "measurements_all.json").write_text(json.dumps(measurements))

    plain_id, dis_id, rule = _INSTRUCTIONS[maneuver]
    lead_end = max(0, man_start - 20)
    nav_start = max(lead_end + 1, man_start - 30)
    use_dis = bool(rng.integers(2)) and dis_id != plain_id
    distance = float(s_frames[man_start] - s_frames[nav_start])
    navigation = [
        _nav_entry(0, lead_end, [], _LEAD_IN_INSTRUCTION[1], _LEAD_IN_INSTRUCTION[0], town, weather, name, n),
        _nav_entry(nav_start, min(n - 1, man_end + 10), [round(distance, 1)] if use_dis else [],
                   rule + ("-dis" if use_dis else ""), dis_id if use_dis else plain_id, town, weather, name, n),
    ]
    notices = []
    if with_notice:
        notice_id, notice_rule = (57, "Notice-08-R") if light_id is not None else (52, "Notice-03")
        notices.append({"frame_id": int(nav_start + 10), "instruction_args": [], "instruction": notice_rule,
                        "instruction_id": notice_id, "town_id": town, "weather_id": weather,
                        "route_path": name, "route_frames": n})
    return GeneratedRoute(name, route_dir, maneuver, town, weather, speed, n, man_start, man_end, segments,
                          navigation, notices, kin["gps"], np.asarray(theta))


def _nav_entry(start, end, args, rule, instruction_id, town, weather, route, n):
    return {"start_frame": int(start), "end_frame": int(end), "instruction_args": args, "instruction": rule,
            "instruction_id": int(instruction_id), "town_id": town, "weather_id": weather, "route_path": route,
            "route_frames": int(n), "bad_case": "False"}


def write_side_files(root: Path, routes: list[GeneratedRoute]) -> None:
    """navigation_instruction_list.txt (JSONL), notice_instruction_list.json, dataset_index.txt."""
    with open(root / "navigation_instruction_list.txt", "w") as f:
        for r in routes:
            for entry in r.navigation:
                f.write(json.dumps(entry) + "\n")
    notices = {r.name: r.notices for r in routes if r.notices}
    (root / "notice_instruction_list.json").write_text(json.dumps(notices))
    (root / "dataset_index.txt").write_text("".join(f"{r.name} {r.num_frames}\n" for r in routes))


def archive_route(route_dir: Path, level: int = 3, remove: bool = True) -> Path:
    """Pack a route folder into ``<route>.tar.zst`` next to it (members ``<route>/...``), as upstream ships them."""
    out = route_dir.parent / f"{route_dir.name}.tar.zst"
    with open(out, "wb") as raw:
        with zstandard.ZstdCompressor(level=level).stream_writer(raw) as zw:
            with tarfile.open(fileobj=zw, mode="w|") as tar:
                for p in sorted(route_dir.rglob("*")):
                    if p.is_file():
                        tar.add(p, arcname=f"{route_dir.name}/{p.relative_to(route_dir)}")
    if remove:
        shutil.rmtree(route_dir)
    return out


def generate_routes(
    out_dir: str | Path,
    num_routes: int,
    seed: int = 0,
    image_size: tuple[int, int] = (800, 600),
    lidar_points: int = 2000,
    maneuvers: tuple[str, ...] | list[str] | None = None,
    scene_graph: bool = False,
    archives: bool = False,
    speed: float = 6.0,
) -> list[GeneratedRoute]:
    """Write ``num_routes`` routes (manoeuvres cycle through ``maneuvers``) and the side files under ``out_dir``.

    ``image_size`` is the (width, height) of each of the four views inside ``rgb_full``.
    """
    if num_routes < 1:
        raise ValueError("num_routes must be >= 1")
    maneuvers = tuple(maneuvers or MANEUVERS)
    root = Path(out_dir)
    root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    routes = []
    for i in range(num_routes):
        route = generate_route(root, i, maneuvers[i % len(maneuvers)], rng, tuple(image_size), lidar_points,
                               speed, scene_graph)
        if archives:
            archive_route(route.path)
        routes.append(route)
    write_side_files(root, routes)
    return routes
