"""CARLA leaderboard-1.0 agent (LangAuto) around :class:`LADDriveAgent`, with LMDrive's sensor rig.

The leaderboard loads this module with ``--agent lad_drive/agent/carla_adapter.py --agent-config
conf/agent/carla.yaml`` and calls ``get_entry_point()``. The adapter turns CARLA's sensor dict into the same
``Observation`` the embedded world produces (BGRA → RGB, views resized to the recorded training size, LiDAR half
sweeps paired like the dataset, GNSS degrees → LMDrive metres, target point and instruction from the global plan)
and returns ``carla.VehicleControl``. Without ``carla``/``leaderboard`` installed it still imports and runs
(a minimal base class stands in), so the whole path is unit-tested on machines without a simulator.
"""

from __future__ import annotations

import math
from enum import Enum
from typing import Any

import cv2
import numpy as np

from lad_drive.agent.config import load_agent_config
from lad_drive.agent.route_planning import RouteInstructionPlanner, RouteTargetPlanner
from lad_drive.errors import ConfigError
from lad_drive.sim.types import Control, Observation

try:  # pragma: no cover - exercised only where the CARLA client wheel is installed
    import carla
except ImportError:  # pragma: no cover - the usual case on training machines
    carla = None

try:  # pragma: no cover - exercised only inside a leaderboard checkout
    from leaderboard.autoagents.autonomous_agent import AutonomousAgent, Track

    LEADERBOARD_AVAILABLE = True
except ImportError:
    LEADERBOARD_AVAILABLE = False

    class Track(Enum):
        """Leaderboard tracks (leaderboard 1.0: SENSORS and MAP)."""

        SENSORS = "SENSORS"
        MAP = "MAP"

    class AutonomousAgent:
        """Stand-in for ``leaderboard.autoagents.autonomous_agent.AutonomousAgent`` (same hooks, no simulator)."""

        def __init__(self, path_to_conf_file: str):
            self.track = Track.SENSORS
            self._global_plan = None
            self._global_plan_world_coord = None
            self.setup(path_to_conf_file)

        def setup(self, path_to_conf_file: str) -> None:
            """Overridden by the agent."""

        def set_global_plan(self, global_plan_gps, global_plan_world_coord) -> None:
            self._global_plan = global_plan_gps
            self._global_plan_world_coord = global_plan_world_coord

        def destroy(self) -> None:
            """Overridden by the agent."""


def get_entry_point() -> str:
    """The leaderboard instantiates the class named here."""
    return "LADDriveCarlaAgent"


def gnss_to_gps_metres(lat_lon: Any, scale: Any) -> np.ndarray:
    """CARLA GNSS (lat, lon) degrees → LMDrive (gps_x, gps_y) metres, the units of the dataset's ``gps_x/gps_y``."""
    return np.asarray(lat_lon, dtype=np.float64)[:2] * np.asarray(scale, dtype=np.float64)


class LADDriveCarlaAgent(AutonomousAgent):
    """Sensor-track leaderboard agent: CARLA sensors → Observation → LADDriveAgent → VehicleControl."""

    def setup(self, path_to_conf_file: str) -> None:
        """``path_to_conf_file``: a delta over conf/agent/default.yaml (e.g. conf/agent/carla.yaml)."""
        from omegaconf import OmegaConf

        from lad_drive.config import load_group

        self.track = Track.SENSORS
        cfg = load_agent_config("carla")
        if path_to_conf_file:
            cfg = OmegaConf.merge(cfg, load_group("agent", path_to_conf_file, base=None, what="--agent-config"))
        self.cfg = cfg
        self.carla_cfg = cfg.carla
        self.camera_ids = dict(self.carla_cfg.camera_ids)
        self.agent = None
        self._dense_plan: list | None = None
        self._target_planner: RouteTargetPlanner | None = None
        self._instruction_planner: RouteInstructionPlanner | None = None
        self._previous_lidar = np.zeros((0, int(self.carla_cfg.lidar_columns)), dtype=np.float32)
        self._tick = 0

    def load_model(self, source: Any = None) -> None:
        """Build the driving agent from ``source`` (checkpoint path or model) or ``agent.carla.checkpoint``."""
        from lad_drive.agent.loading import build_agent

        source = source if source is not None else self.carla_cfg.checkpoint
        if source is None:
            raise ConfigError("no checkpoint: set agent.carla.checkpoint or the LAD_AGENT_CKPT environment variable")
        self.agent = build_agent(source, self.cfg)

    def sensors(self) -> list[dict]:
        """LMDrive's evaluation rig (four cameras, LiDAR, IMU, GNSS, speedometer)."""
        from omegaconf import OmegaConf

        return [dict(s) for s in OmegaConf.to_container(self.carla_cfg.sensors, resolve=True)]

    def set_global_plan(self, global_plan_gps, global_plan_world_coord) -> None:
        """Keep the dense plan: the leaderboard's own copy is downsampled to ~50 m spacing."""
        super().set_global_plan(global_plan_gps, global_plan_world_coord)
        self._dense_plan = list(global_plan_gps)
        self._target_planner = None

    def _plan_points(self) -> tuple[np.ndarray, list]:
        plan = self._dense_plan or self._global_plan
        if not plan:
            raise ConfigError("the leaderboard has not set a global plan (set_global_plan) before run_step")
        scale = self.carla_cfg.gps_scale
        points = np.stack([gnss_to_gps_metres((p["lat"], p["lon"]), scale) for p, _ in plan])
        return points, [option for _, option in plan]

    def _planners(self) -> tuple[RouteTargetPlanner, RouteInstructionPlanner]:
        if self._target_planner is None:
            points, options = self._plan_points()
            rp = self.carla_cfg.route_planner
            self._target_planner = RouteTargetPlanner(points, rp.min_distance_m, rp.max_distance_m)
            self._instruction_planner = RouteInstructionPlanner(
                options, self._target_planner.cumulative, self.carla_cfg.instructions
            )
        return self._target_planner, self._instruction_planner

    def _camera(self, input_data: dict, view: str) -> np.ndarray:
        sensor_id = self.camera_ids[view]
        if sensor_id not in input_data:
            raise ValueError(f"sensor {sensor_id!r} missing from the leaderboard input (see agent.carla.sensors)")
        bgra = np.asarray(input_data[sensor_id][1])
        rgb = np.ascontiguousarray(bgra[:, :, 2::-1])  # BGRA → RGB
        width, height = (int(v) for v in self.carla_cfg.camera_input_size)
        if rgb.shape[:2] != (height, width):
            interpolation = cv2.INTER_AREA if rgb.shape[1] > width else cv2.INTER_LINEAR
            rgb = cv2.resize(rgb, (width, height), interpolation=interpolation)
        return rgb

    def observation(self, input_data: dict, timestamp: float) -> Observation:
        """CARLA sensor dict ``{id: (frame, data)}`` → the embedded world's ``Observation``."""
        cameras = {view: self._camera(input_data, view) for view in self.camera_ids}
        columns = int(self.carla_cfg.lidar_columns)
        lidar = np.asarray(input_data["lidar"][1], dtype=np.float32).reshape(-1, columns)[:, :4]
        lidar_odd, self._previous_lidar = self._previous_lidar, lidar
        gps = gnss_to_gps_metres(input_data["gps"][1], self.carla_cfg.gps_scale)
        compass = float(input_data["imu"][1][-1])
        if math.isnan(compass):  # CARLA's IMU occasionally reports NaN at spawn
            compass = 0.0
        speed = float(input_data["speed"][1]["speed"])
        target_planner, instruction_planner = self._planners()
        target = target_planner.step(gps)
        instruction_id, text = instruction_planner.current(target_planner.index)
        observation = Observation(
            cameras=cameras,
            lidar=lidar,
            lidar_odd=lidar_odd,
            speed=speed,
            compass=compass,
            gps=(float(gps[0]), float(gps[1])),
            target_point=(float(target[0]), float(target[1])),
            instruction_id=instruction_id,
            instruction_args=[],
            instruction_text=text,
            tick=self._tick,
        )
        self._tick += 1
        return observation

    def run_step(self, input_data: dict, timestamp: float):
        if self.agent is None:
            self.load_model()
        control = self.agent.step(self.observation(input_data, timestamp), timestamp=float(timestamp))
        return to_vehicle_control(control)

    def destroy(self) -> None:
        self.agent = None


def to_vehicle_control(control: Control):
    """``carla.VehicleControl`` when the CARLA client is installed, else the project's ``Control``."""
    if carla is None:
        return control
    vehicle_control = carla.VehicleControl()
    vehicle_control.steer = float(control.steer)
    vehicle_control.throttle = float(control.throttle)
    vehicle_control.brake = float(control.brake)
    return vehicle_control
