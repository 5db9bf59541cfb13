"""Write one expert drive as an LMDrive route folder (rgb_full, lidar, lidar_odd, measurements_full, ...).

Beside LMDrive's folders, ``road_bev/%04d.png`` holds the drivable area around the car (a privileged map view the
embedded world knows exactly; LMDrive's own data has no such file and packs without it).

``lidar_odd/%04d`` of frame t is the intermediate tick *after* t, so a frame's files are completed when the next
observation arrives; the last frame reuses its own intermediate sweep (the route ends there).
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from pathlib import Path

import cv2
import numpy as np

from lad_drive.data.shards import npy_bytes
from lad_drive.sim.cameras import stack_rgb_full
from lad_drive.sim.navigation import NOTICE_BRAKING, NOTICE_LIGHT, Stretch, frame_segments
from lad_drive.sim.types import Observation, RouteSpec

FRAME_FOLDERS = ("rgb_full", "lidar", "lidar_odd", "measurements_full", "road_bev")
# What a recorded route holds, part of the pipeline's data fingerprint: routes recorded by an older recorder are
# made again (2: the road_bev grids).
RECORDING_FORMAT = 2
LENGTH_CLASSES = ((150.0, "tiny"), (500.0, "short"), (float("inf"), "long"))


def length_class(route_length_m: float) -> str:
    """LangAuto's track by route length: tiny < 150 m, short 150-500 m, long > 500 m."""
    return next(name for limit, name in LENGTH_CLASSES if route_length_m < limit)


def route_folder_name(spec: RouteSpec, route_length_m: float, seed: int, index: int, recorder_cfg) -> str:
    """``routes_town{XX}_{tiny|short|long}_w{W}_{MM_DD_HH_MM_SS}`` with a seed-derived, unique timestamp."""
    track = spec.suite if spec.suite in ("tiny", "short", "long") else length_class(route_length_m)
    origin = datetime.fromisoformat(str(recorder_cfg.timestamp_origin))
    stamp = origin + timedelta(seconds=int(seed) * int(recorder_cfg.seed_stride_s)
                               + int(index) * int(recorder_cfg.timestamp_step_s))
    return f"routes_town{spec.town_id:02d}_{track}_w{spec.weather_id}_{stamp.strftime('%m_%d_%H_%M_%S')}"


@dataclass
class RouteRecording:
    name: str
    num_frames: int
    navigation: list[dict] = field(default_factory=list)
    notices: list[dict] = field(default_factory=list)


class RouteRecorder:
    def __init__(self, root: Path, name: str, spec: RouteSpec, jpeg_quality: int):
        self.dir = Path(root) / name
        if self.dir.exists():  # a re-run (`--force`) replaces the route, it never mixes frames of two drives
            shutil.rmtree(self.dir)
        self.name = name
        self.spec = spec
        self.jpeg_quality = int(jpeg_quality)
        for sub in FRAME_FOLDERS:
            (self.dir / sub).mkdir(parents=True, exist_ok=True)
        self.measurements: list[dict] = []
        self.progress: list[float] = []
        self._pending_odd_for: int | None = None
        self._brake_flags: list[bool] = []
        self._light_notices: list[tuple[int, int]] = []  # (frame, light state) when a light starts affecting us
        self._last_light = None

    def _path(self, folder: str, frame: int, ext: str) -> Path:
        return self.dir / folder / f"{frame:04d}.{ext}"

    def add(self, obs: Observation, measurements: dict, actors: dict, progress: float,
            road_bev: np.ndarray | None = None) -> None:
        """Record frame ``len(self.measurements)`` (its odd sweep arrives with the next observation); ``road_bev``:
        the frame's drivable-area grid (World.road_bev), written as a lossless PNG."""
        t = len(self.measurements)
        if self._pending_odd_for is not None:
            self._write_odd(self._pending_odd_for, obs.lidar_odd)
        rgb = stack_rgb_full(obs.cameras)
        ok, buf = cv2.imencode(".jpg", rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:
            raise RuntimeError(f"JPEG encoding failed for {self.name} frame {t}")
        self._path("rgb_full", t, "jpg").write_bytes(buf.tobytes())
        self._path("lidar", t, "npy").write_bytes(npy_bytes(obs.lidar.astype(np.float16)))
        if road_bev is not None:
            ok, png = cv2.imencode(".png", np.asarray(road_bev, np.uint8))
            if not ok:
                raise RuntimeError(f"PNG encoding failed for {self.name} frame {t}")
            self._path("road_bev", t, "png").write_bytes(png.tobytes())
        full = dict(measurements)
        full["actors_data"] = actors
        full["stop_sign"] = None
        self._path("measurements_full", t, "json").write_text(json.dumps(full))
        self.measurements.append(measurements)
        self.progress.append(float(progress))
        self._brake_flags.append(bool(measurements.get("should_brake")))
        light = measurements.get("affected_light_id")
        if light is not None and light != self._last_light and str(light) in actors:
            self._light_notices.append((t, int(actors[str(light)]["sta"])))
        self._last_light = light
        self._pending_odd_for = t
        self._last_odd = obs.lidar_odd

    def _write_odd(self, frame: int, sweep: np.ndarray) -> None:
        self._path("lidar_odd", frame, "npy").write_bytes(npy_bytes(sweep.astype(np.float16)))

    def finish(self, stretches: list[Stretch], min_frames: int, notice_gap: int,
               next_odd: np.ndarray | None = None) -> RouteRecording:
        """Write the last odd sweep and ``measurements_all.json``; return the side-file entries of this route."""
        if self._pending_odd_for is not None:
            self._write_odd(self._pending_odd_for, next_odd if next_odd is not None else self._last_odd)
        (self.dir / "measurements_all.json").write_text(json.dumps(self.measurements))
        n = len(self.measurements)
        spec = self.spec
        common = {"town_id": spec.town_id, "weather_id": spec.weather_id, "route_path": self.name, "route_frames": n}
        navigation = []
        for seg in frame_segments(stretches, np.asarray(self.progress), min_frames):
            st: Stretch = seg["stretch"]
            navigation.append({"start_frame": seg["start_frame"], "end_frame": seg["end_frame"],
                               "instruction_args": list(st.args), "instruction": st.rule,
                               "instruction_id": st.instruction_id, **common, "bad_case": "False"})
        notices = []
        last = -notice_gap
        for t in range(1, n):
            if self._brake_flags[t] and not self._brake_flags[t - 1] and t - last >= notice_gap:
                notices.append({"frame_id": t, "instruction_args": [], "instruction": NOTICE_BRAKING[0],
                                "instruction_id": NOTICE_BRAKING[1], **common})
                last = t
        for t, state in self._light_notices:
            rule, iid = NOTICE_LIGHT[state]
            notices.append({"frame_id": t, "instruction_args": [], "instruction": rule, "instruction_id": iid, **common})
        notices.sort(key=lambda e: e["frame_id"])
        return RouteRecording(self.name, n, navigation, notices)
