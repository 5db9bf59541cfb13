"""LMDrive ``actors_data`` -> other actors in the ego frame, and the state of the traffic light affecting ego.

Assumed convention of LMDrive's ``actors_data`` entries (documented in docs/data.md): ``loc`` = CARLA world
[x, y, z], ``ori`` = CARLA world forward unit vector, ``box`` = half extents [ex, ey(, ez)], ``vel`` = world
velocity vector, ``tpe`` 0 vehicle / 1 walker / 2 traffic light, ``sta`` = carla.TrafficLightState
(0 red, 1 yellow, 2 green, 3 off, 4 unknown).
"""

from __future__ import annotations

import math

import numpy as np

from lad_drive.data.frames import carla_world_to_gps, carla_yaw_to_compass, gps_to_ego, relative_yaw

ACTOR_COLUMNS = ("x", "y", "yaw", "length", "width", "speed", "type")
ACTOR_TYPES = {0: "vehicle", 1: "walker"}
TRAFFIC_LIGHT_TYPE = 2
# carla.TrafficLightState values kept as-is; Off / Unknown (3, 4) carry no red/yellow/green meaning -> -1.
LIGHT_STATES = {0: "red", 1: "yellow", 2: "green"}
NO_LIGHT = -1


def _vec(value, n: int) -> list[float] | None:
    try:
        out = [float(v) for v in value][:n]
    except (TypeError, ValueError):
        return None
    return out if len(out) == n and all(math.isfinite(v) for v in out) else None


def actors_to_ego(actors_data: dict | None, ego_world_xy: tuple[float, float], theta: float) -> np.ndarray:
    """Vehicles and walkers as float32 (M, 7): x, y, yaw (ego frame), length, width, speed (m/s), type.

    Entries with missing or non-finite fields are left out (they cannot be placed).
    """
    rows = []
    ego_gps = np.array(carla_world_to_gps(*ego_world_xy), dtype=np.float64)
    for actor in (actors_data or {}).values():
        if not isinstance(actor, dict):
            continue
        kind = actor.get("tpe")
        if kind not in ACTOR_TYPES:
            continue
        loc, ori, box = _vec(actor.get("loc"), 2), _vec(actor.get("ori"), 2), _vec(actor.get("box"), 2)
        vel = _vec(actor.get("vel"), 2) or [0.0, 0.0]
        if loc is None or ori is None or box is None:
            continue
        pos = gps_to_ego(np.array(carla_world_to_gps(*loc)), ego_gps, theta)
        compass = carla_yaw_to_compass(math.atan2(ori[1], ori[0]))
        rows.append([pos[0], pos[1], relative_yaw(compass, theta), 2 * box[0], 2 * box[1], math.hypot(*vel), kind])
    return np.asarray(rows, dtype=np.float32).reshape(-1, len(ACTOR_COLUMNS))


def light_state(actors_data: dict | None, affected_light_id) -> int:
    """State of the light named by ``affected_light_id`` (0 red, 1 yellow, 2 green), else -1."""
    if affected_light_id is None or not actors_data:
        return NO_LIGHT
    light = actors_data.get(str(affected_light_id))
    if not isinstance(light, dict) or light.get("tpe") != TRAFFIC_LIGHT_TYPE:
        return NO_LIGHT
    try:
        state = int(light.get("sta"))
    except (TypeError, ValueError):
        return NO_LIGHT
    return state if state in LIGHT_STATES else NO_LIGHT
