"""The typed shape of the embedded world's config (``conf/sim/``): every part, section and key with its type, no
values.

``conf/sim/*.yaml`` give the values; :func:`lad_drive.sim.config.load_sim_config` and every world built from a
composed config (:func:`lad_drive.sim.config.as_sim_config`) merge them onto :class:`SimConfig`, so a misspelt key
or a value of the wrong type fails once, naming the key, instead of an AttributeError (or a setting silently
ignored) in the middle of a data collection or a closed-loop suite.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from omegaconf import MISSING


# --- world.yaml ------------------------------------------------------------------------------------------------
@dataclass
class Road:
    lane_width_m: float = MISSING
    approach_length_m: float = MISSING
    arm_length_m: float = MISSING
    junction_half_size_m: float = MISSING
    junction_fillet_m: float = MISSING
    roundabout_radius_m: float = MISSING
    roundabout_entry_radius_m: float = MISSING
    roundabout_flare_m: float = MISSING
    lane_change_length_m: float = MISSING
    oncoming_lanes: int = MISSING
    speed_limit_mps: float = MISSING
    sample_spacing_m: float = MISSING
    end_extension_m: float = MISSING


@dataclass
class Ego:
    length_m: float = MISSING
    width_m: float = MISSING
    height_m: float = MISSING
    max_steer_angle_deg: float = MISSING
    max_accel_mps2: float = MISSING
    max_brake_decel_mps2: float = MISSING
    drag_per_s: float = MISSING
    max_speed_mps: float = MISSING
    initial_speed_mps: float = MISSING


@dataclass
class Traffic:
    spawn_spacing_m: float = MISSING
    min_gap_to_ego_m: float = MISSING
    speed_range_mps: list[float] = MISSING
    despawn_distance_m: float = MISSING
    lane_drop_despawn_m: float = MISSING
    stuck_despawn_s: float = MISSING
    dead_end_overrun_m: float = MISSING
    off_lane_widths: float = MISSING
    max_vehicles: int = MISSING
    lane_changes: bool = MISSING
    length_m: float = MISSING
    width_m: float = MISSING
    height_m: float = MISSING


@dataclass
class Infractions:
    offroad_max_m: float = MISSING
    timeout_s_per_m: float = MISSING
    timeout_offset_s: float = MISSING
    blocked_speed_mps: float = MISSING
    blocked_time_s: float = MISSING
    collision_cooldown_s: float = MISSING
    layout_margin_m: float = MISSING
    completion_threshold_pct: float = MISSING
    route_search_window_m: float = MISSING
    lane_tolerance_m: float = MISSING
    max_route_time_factor: float = MISSING


@dataclass
class TrafficLights:
    green_s: float = MISSING
    yellow_s: float = MISSING
    affect_distance_m: float = MISSING
    pole_offset_m: float = MISSING
    pole_height_m: float = MISSING
    head_height_m: float = MISSING


@dataclass
class RouteNodes:
    spacing_m: float = MISSING
    min_distance_m: float = MISSING
    future_waypoints: int = MISSING


@dataclass
class MapRaster:
    px_per_m: float = MISSING
    margin_m: float = MISSING


@dataclass
class World:
    physics_dt_s: float = MISSING
    substeps_per_tick: int = MISSING
    road: Road = field(default_factory=Road)
    ego: Ego = field(default_factory=Ego)
    traffic: Traffic = field(default_factory=Traffic)
    infractions: Infractions = field(default_factory=Infractions)
    traffic_lights: TrafficLights = field(default_factory=TrafficLights)
    route_nodes: RouteNodes = field(default_factory=RouteNodes)
    actors_radius_m: float = MISSING
    max_ticks_factor: float = MISSING
    map_raster: MapRaster = field(default_factory=MapRaster)


# --- sensors.yaml ----------------------------------------------------------------------------------------------
@dataclass
class Mount:
    x: float = MISSING
    y: float = MISSING
    z: float = MISSING
    yaw_deg: float = MISSING


@dataclass
class Colours:
    sky: list[int] = MISSING
    ground: list[int] = MISSING
    road: list[int] = MISSING
    junction: list[int] = MISSING
    marking: list[int] = MISSING
    centre_marking: list[int] = MISSING
    light_pole: list[int] = MISSING
    light: list[Any] = MISSING  # [red, yellow, green], each RGB
    vehicle: list[Any] = MISSING  # the vehicle palette, each RGB


@dataclass
class Cameras:
    width: int = MISSING
    height: int = MISSING
    fov_deg: float = MISSING
    max_distance_m: float = MISSING
    jpeg_quality: int = MISSING
    views: dict[str, Mount] = field(default_factory=dict)
    colours: Colours = field(default_factory=Colours)
    marking_width_m: float = MISSING
    dash_length_m: float = MISSING
    dash_gap_m: float = MISSING
    night_weathers: list[int] = MISSING
    night_brightness: float = MISSING


@dataclass
class Lidar:
    x: float = MISSING
    y: float = MISSING
    z: float = MISSING
    range_m: float = MISSING
    channels: int = MISSING
    upper_fov_deg: float = MISSING
    lower_fov_deg: float = MISSING
    azimuth_resolution_deg: float = MISSING
    noise_std_m: float = MISSING
    barrier_height_m: float = MISSING
    vehicle_intensity: float = MISSING
    barrier_intensity: float = MISSING
    ground_intensity: float = MISSING


@dataclass
class Gnss:
    noise_std_m: float = MISSING


@dataclass
class Sensors:
    cameras: Cameras = field(default_factory=Cameras)
    lidar: Lidar = field(default_factory=Lidar)
    gnss: Gnss = field(default_factory=Gnss)


# --- expert.yaml -----------------------------------------------------------------------------------------------
@dataclass
class SpeedPID:
    kp: float = MISSING
    ki: float = MISSING
    kd: float = MISSING
    window: int = MISSING


@dataclass
class Expert:
    target_speed_mps: float = MISSING
    turn_speed_mps: float = MISSING
    junction_slow_decel_mps2: float = MISSING
    junction_slow_margin_m: float = MISSING
    lookahead_base_m: float = MISSING
    lookahead_gain_s: float = MISSING
    steer_gain: float = MISSING
    speed_pid: SpeedPID = field(default_factory=SpeedPID)
    max_throttle: float = MISSING
    brake_gain: float = MISSING
    brake_margin_mps: float = MISSING
    follow_time_gap_s: float = MISSING
    follow_min_gap_m: float = MISSING
    follow_decel_mps2: float = MISSING
    lead_lateral_tolerance_m: float = MISSING
    hazard_horizon_s: float = MISSING
    hazard_radius_m: float = MISSING
    hazard_time_step_s: float = MISSING
    hazard_min_speed_mps: float = MISSING
    hazard_scan_m: float = MISSING
    notice_min_gap_frames: int = MISSING
    light_stop_margin_m: float = MISSING
    light_stop_decel_mps2: float = MISSING


# --- suites.yaml -----------------------------------------------------------------------------------------------
@dataclass
class Suite:
    num_routes: int = MISSING
    length_m: list[float] = MISSING  # [min, max] route length
    modules: list[int] = MISSING  # [min, max] road pieces
    traffic_density: list[float] = MISSING  # [min, max], uniform per route


@dataclass
class Straight:
    length_m: list[float] = MISSING
    lanes: list[int] = MISSING
    lane_change_prob: float = MISSING


@dataclass
class Suites:
    tiny: Suite = field(default_factory=Suite)
    short: Suite = field(default_factory=Suite)
    long: Suite = field(default_factory=Suite)
    train: Suite = field(default_factory=Suite)
    crossroads: Suite = field(default_factory=Suite)
    piece_weights: dict[str, float] = field(default_factory=dict)
    straight: Straight = field(default_factory=Straight)
    traffic_light_prob: float = MISSING
    towns: list[int] = MISSING
    weathers: list[int] = MISSING  # inclusive [first, last] LMDrive weather id
    distance_variant_prob: float = MISSING
    instruction_lead_m: list[float] = MISSING
    instruction_tail_m: float = MISSING
    max_attempts: int = MISSING
    min_segment_frames: int = MISSING


# --- recorder.yaml ---------------------------------------------------------------------------------------------
@dataclass
class Recorder:
    min_route_frames: int = MISSING
    drop_failed_routes: bool = MISSING
    drop_collision_routes: bool = MISSING
    timestamp_origin: str = MISSING
    timestamp_step_s: int = MISSING
    seed_stride_s: int = MISSING
    preview_routes: int = MISSING
    multiprocessing_context: str = MISSING


@dataclass
class SimConfig:
    world: World = field(default_factory=World)
    sensors: Sensors = field(default_factory=Sensors)
    expert: Expert = field(default_factory=Expert)
    suites: Suites = field(default_factory=Suites)
    recorder: Recorder = field(default_factory=Recorder)
