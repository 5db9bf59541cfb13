"""Closed-loop data types shared by the embedded world, the CARLA adapter and the agent (contract C4).

Kept free of highway-env / pygame imports so the agent and the CARLA adapter can import them anywhere.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

CAMERA_RIG_VIEWS: tuple[str, ...] = ("front", "left", "right", "rear")


def clamp(value: float, low: float, high: float) -> float:
    """``np.clip`` of one float, without its array overhead (the expert and the physics call it every tick)."""
    return min(max(float(value), low), high)


@dataclass(frozen=True)
class Control:
    """One vehicle command in CARLA's convention: steer in [-1, 1] (positive = right), throttle and brake in [0, 1]."""

    steer: float = 0.0
    throttle: float = 0.0
    brake: float = 0.0

    def clipped(self) -> Control:
        return Control(steer=clamp(self.steer, -1.0, 1.0), throttle=clamp(self.throttle, 0.0, 1.0),
                       brake=clamp(self.brake, 0.0, 1.0))


@dataclass
class Observation:
    """What a sensor-only agent sees at one tick, in the LMDrive rig and units.

    ``cameras``: view -> uint8 HxWx3 RGB (front, left, right, rear). ``lidar`` / ``lidar_odd``: float32 [N, 4]
    (x, y, z, intensity) in the LMDrive raw sensor frame (``frames.lmdrive_lidar_to_ego`` turns them into ego axes);
    ``lidar`` is the half sweep of this tick, ``lidar_odd`` the half of the intermediate tick before it.
    ``speed`` m/s; ``compass`` rad (LMDrive: clockwise from north); ``gps`` (gps_x, gps_y) metres (north, east);
    ``target_point`` the route target point in the same GNSS metres.
    """

    cameras: dict[str, np.ndarray]
    lidar: np.ndarray
    lidar_odd: np.ndarray
    speed: float
    compass: float
    gps: tuple[float, float]
    target_point: tuple[float, float]
    instruction_id: int
    instruction_args: list
    instruction_text: str
    tick: int
    command: int = -1  # RoadOption (1..6) of the route planner's near node: privileged, not for sensor-only agents
    notice_text: str | None = None
    notice_id: int | None = None  # LMDrive id of ``notice_text`` (50 pedestrian, 51 bicycle, ...)


@dataclass(frozen=True)
class ModuleSpec:
    """One road piece of a route: ``kind`` is straight / intersection / tjunction / roundabout."""

    kind: str
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class RouteSpec:
    """A seeded, self-contained description of one route: road pieces, traffic seed, labels.

    ``scene_seed`` drives traffic and appearance; routes that share it and their road pieces differ only by the
    instruction (the instruction-following family uses this). The benchmark tracks (``lad_drive.sim.benchmark``)
    may add ``misleading`` (``{"probability", "steps"}``: misleading instructions on instruction changes) and
    ``crossings`` (pedestrians / cyclists crossing the route, one dict each); both are left out of ``to_dict``
    when unset, so the default suites' specs (and every file that records them) are unchanged.
    """

    route_id: str
    suite: str
    modules: tuple[ModuleSpec, ...]
    scene_seed: int
    town_id: int
    weather_id: int
    traffic_density: float
    family: str = "mixed"
    misleading: dict[str, Any] | None = None
    crossings: tuple[dict[str, Any], ...] = ()

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["modules"] = [{"kind": m.kind, "params": dict(m.params)} for m in self.modules]
        if self.misleading is None:
            del data["misleading"]
        if self.crossings:
            data["crossings"] = [dict(c) for c in self.crossings]
        else:
            del data["crossings"]
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RouteSpec:
        modules = tuple(ModuleSpec(m["kind"], dict(m.get("params", {}))) for m in data["modules"])
        return cls(
            route_id=str(data["route_id"]),
            suite=str(data["suite"]),
            modules=modules,
            scene_seed=int(data["scene_seed"]),
            town_id=int(data["town_id"]),
            weather_id=int(data["weather_id"]),
            traffic_density=float(data["traffic_density"]),
            family=str(data.get("family", "mixed")),
            misleading=dict(data["misleading"]) if data.get("misleading") is not None else None,
            crossings=tuple(dict(c) for c in data.get("crossings") or ()),
        )
