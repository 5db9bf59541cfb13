"""The ego vehicle and traffic on highway-env kinematics.

Control map (CARLA command -> highway-env bicycle model, see docs/embedded_world.md):
front-wheel angle = steer * max_steer_angle (positive steer = right = clockwise heading change on screen, which is
CARLA's sign); acceleration = throttle * max_accel - brake * max_brake_decel - drag * speed; speed never goes
negative (no reverse gear).
"""

from __future__ import annotations

import logging
import math

import numpy as np
from highway_env.road.road import Road
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle

from lad_drive.sim.cameras import BoxActor
from lad_drive.sim.scene import Scene
from lad_drive.sim.types import Control, clamp

EGO_ID = 0
# highway-env warns each time a vehicle's nearest lane and its planned route disagree inside a junction; harmless.
logging.getLogger("highway_env").setLevel(logging.ERROR)


class EgoVehicle(Vehicle):
    """highway-env's kinematic bicycle driven by CARLA-style controls."""

    def __init__(self, road: Road, position, heading: float, speed: float, ego_cfg):
        super().__init__(road, position, heading, speed)
        self.LENGTH = float(ego_cfg.length_m)
        self.WIDTH = float(ego_cfg.width_m)
        self.HEIGHT = float(ego_cfg.height_m)
        self.diagonal = math.hypot(self.LENGTH, self.WIDTH)
        self.MAX_SPEED = float(ego_cfg.max_speed_mps)
        self.cfg = ego_cfg
        self.actor_id = EGO_ID
        self.check_collisions = False  # the infraction monitor checks contacts itself
        self.control = Control()

    def apply(self, control: Control) -> None:
        self.control = control.clipped()

    def step(self, dt: float) -> None:
        c = self.control
        accel = (c.throttle * float(self.cfg.max_accel_mps2) - c.brake * float(self.cfg.max_brake_decel_mps2)
                 - float(self.cfg.drag_per_s) * self.speed)
        accel = max(accel, -self.speed / dt)  # brake to a stop, never into reverse
        self.action = {"steering": c.steer * math.radians(float(self.cfg.max_steer_angle_deg)), "acceleration": accel}
        self.crashed = False  # collisions have no physical effect; they are scored
        super().step(dt)
        self.speed = clamp(self.speed, 0.0, self.MAX_SPEED)


class TrafficVehicle(IDMVehicle):
    """IDM + MOBIL traffic with a stable id and box size for the sensors and actors_data."""

    HEIGHT = 1.6
    actor_id = -1

    def step(self, dt: float) -> None:
        super().step(dt)
        self.speed = max(self.speed, 0.0)


def spawn_traffic(scene: Scene, road: Road, ego: EgoVehicle, traffic_cfg, density: float,
                  rng: np.random.Generator) -> list[TrafficVehicle]:
    """Place IDM vehicles along the lanes (not in junction connectors), deterministic in ``rng``."""
    if density <= 0:
        return []
    spacing = float(traffic_cfg.spawn_spacing_m) / density
    lo, hi = (float(v) for v in traffic_cfg.speed_range_mps)
    candidates = []
    for sl in scene.lanes:
        d = sl.definition
        if not d.traffic or (d.left == "none" and d.right == "none"):
            continue
        s = float(rng.uniform(0.0, spacing))
        while s < sl.lane.length - 2.0:
            candidates.append((sl, s))
            s += spacing * float(rng.uniform(0.7, 1.3))
    rng.shuffle(candidates)
    vehicles: list[TrafficVehicle] = []
    min_gap = float(traffic_cfg.min_gap_to_ego_m)
    length, width = float(traffic_cfg.length_m), float(traffic_cfg.width_m)
    for sl, s in candidates:
        if len(vehicles) >= int(traffic_cfg.max_vehicles):
            break
        pos = sl.lane.position(s, 0.0)
        if np.linalg.norm(pos - ego.position) < min_gap:
            continue
        if any(np.linalg.norm(pos - v.position) < length + 4.0 for v in vehicles):
            continue
        speed = float(rng.uniform(lo, hi))
        v = TrafficVehicle(road, pos, sl.lane.heading_at(s), speed, target_lane_index=sl.index, target_speed=speed,
                           enable_lane_change=bool(traffic_cfg.lane_changes))
        v.LENGTH, v.WIDTH, v.HEIGHT = length, width, float(traffic_cfg.height_m)
        v.diagonal = math.hypot(length, width)
        v.check_collisions = False
        v.actor_id = 1000 + len(vehicles)
        destinations = _reachable_ends(scene, sl.index[1])
        if destinations:
            v.plan_route_to(destinations[int(rng.integers(len(destinations)))])
        vehicles.append(v)
    return vehicles


def _reachable_ends(scene: Scene, start: str) -> list[str]:
    """Nodes with no way on (arm ends, the route end) reachable from ``start``: where a vehicle can leave."""
    graph = scene.network.graph
    seen, stack, ends = {start}, [start], []
    while stack:
        node = stack.pop()
        nexts = list(graph.get(node, {}))
        if not nexts:
            ends.append(node)
        for n in nexts:
            if n not in seen:
                seen.add(n)
                stack.append(n)
    return sorted(ends)


def as_box(vehicle: Vehicle) -> BoxActor:
    return BoxActor(int(vehicle.actor_id), float(vehicle.position[0]), float(vehicle.position[1]),
                    float(vehicle.heading), float(vehicle.LENGTH), float(vehicle.WIDTH), float(vehicle.HEIGHT), 0)
