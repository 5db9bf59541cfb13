"""The typed shape of the agent config (``conf/agent/``): every section and key with its type, no values.

``conf/agent/default.yaml`` gives the values; :func:`lad_drive.agent.config.load_agent_config` merges it (and a
delta file, and overrides) onto this schema, so a misspelt key or a value of the wrong type is an error naming the
key at load time instead of an AttributeError (or a silently ignored setting) deep inside the agent.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from omegaconf import MISSING


@dataclass
class PID:
    k_p: float = MISSING
    k_i: float = MISSING
    k_d: float = MISSING
    window: int = MISSING


@dataclass
class Controller:
    turn_pid: PID = field(default_factory=PID)
    speed_pid: PID = field(default_factory=PID)
    aim_waypoints: list[int] = MISSING
    speed_waypoints: list[int] = MISSING
    waypoint_dt_s: float = MISSING
    max_throttle: float = MISSING
    clip_delta: float = MISSING
    brake_speed: float = MISSING
    brake_ratio: float = MISSING
    brake_value: float = MISSING
    brake_deadzone: float = MISSING
    brake_cuts_throttle: float = MISSING
    steer_scale: float = MISSING
    min_speed_for_steer: float = MISSING
    initial_brake_ticks: int = MISSING
    max_lateral_accel_mps2: float | None = MISSING


@dataclass
class Buffer:
    max_frames: int | None = MISSING
    frame_interval_s: float = MISSING
    reset_on_instruction_change: bool = MISSING


@dataclass
class Inference:
    tick_s: float = MISSING
    seed: int = MISSING
    autocast_bf16: bool = MISSING
    cache_frame_queries: bool = MISSING
    head_dtype: str = MISSING
    decoder_dtype: str = MISSING
    pack_weights: bool = MISSING
    drivable_filter: bool | None = MISSING
    drivable_threshold: float | None = MISSING
    target_margin_m: float | None = MISSING
    device: str = MISSING
    num_threads: int = MISSING


@dataclass
class ClosedLoop:
    suite: str = MISSING
    max_ticks: int | None = MISSING
    bev_every: int = MISSING
    bev_range_m: list[float] = MISSING
    gif_speedup: float = MISSING


@dataclass
class Preprocess:
    cameras: Any = MISSING  # null (the checkpoint's pack-time sizes) or a pack `cameras` block
    lidar_ego_half_extent_m: float | None = MISSING


@dataclass
class Expect:
    model_name: str | None = MISSING


@dataclass
class SafetyBrakeConfig:
    """A LiDAR corridor test — ``agent.safety_brake`` and ``agent.kerb_avoidance`` (lad_drive/agent/safety_brake.py
    builds both on these fields): the corridor's half width, the braking distance (``min_distance_m`` + ``headway_s``
    x speed), which returns count (their height band) and how many of them make an obstacle. The values are
    conf/agent/default.yaml's."""

    enabled: bool = MISSING
    half_width_m: float = MISSING
    min_distance_m: float = MISSING
    headway_s: float = MISSING
    min_height_m: float = MISSING
    max_height_m: float = MISSING
    min_points: int = MISSING
    sensor_height_m: float = MISSING  # the clouds' origin is the sensor: the ground lies this far below it
    sensor_x_m: float = MISSING       # ... and this far ahead of the vehicle's origin (the trajectories' frame)


@dataclass
class AgentConfig:
    controller: Controller = field(default_factory=Controller)
    buffer: Buffer = field(default_factory=Buffer)
    inference: Inference = field(default_factory=Inference)
    safety_brake: SafetyBrakeConfig = field(default_factory=SafetyBrakeConfig)
    kerb_avoidance: SafetyBrakeConfig = field(default_factory=SafetyBrakeConfig)  # the same corridor, kerb-high returns
    closed_loop: ClosedLoop = field(default_factory=ClosedLoop)
    preprocess: Preprocess = field(default_factory=Preprocess)
    expect: Expect = field(default_factory=Expect)
    carla: Any = None  # the CARLA adapter's section (conf/agent/carla.yaml): sensors, planner, instructions

