"""Pedestrians and cyclists crossing the route (LMDrive's Scenario3 / Scenario4, notices 50 / 51).

A crossing is part of a route spec (``RouteSpec.crossings``, drawn by ``lad_drive.sim.benchmark``), so a route with
crossings is as reproducible as any other. Each actor waits at the road side ``start_offset_m`` from the route
centreline at arc length ``route_s`` and crosses perpendicular to the route, at constant speed, once the ego's route
progress reaches ``route_s - trigger_m``; it is gone when it reaches the other side. It is kinematic: traffic does not
see it, the ego's sensors and the privileged expert do, and the infraction monitor scores a contact (a pedestrian as
LB1.0's ``collisions_pedestrian``, a cyclist — a vehicle in CARLA — as ``collisions_vehicle``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from lad_drive.sim.cameras import BoxActor
from lad_drive.sim.scene import RoutePath

KINDS = ("pedestrian", "cyclist")
WAITING, CROSSING, GONE = "waiting", "crossing", "gone"
ACTOR_ID_BASE = 7000  # above traffic ids and below nothing else the world numbers (lights are 5000 + ...)
CARLA_TYPES = {"pedestrian": "walker.pedestrian.embedded", "cyclist": "vehicle.embedded.bicycle"}
COLLISION_KEYS = {"pedestrian": "collisions_pedestrian", "cyclist": "collisions_vehicle"}
ACTORS_TPE = {"pedestrian": 1, "cyclist": 0}  # LMDrive actors_data: 0 vehicle (bicycles are vehicles), 1 walker


@dataclass
class CrossingActor:
    """One crossing pedestrian or cyclist; duck-types the vehicle attributes the expert and the monitor read."""

    actor_id: int
    kind: str
    start: np.ndarray
    end: np.ndarray
    cruise_speed: float
    trigger_s: float
    LENGTH: float
    WIDTH: float
    HEIGHT: float
    colour: tuple
    state: str = WAITING
    position: np.ndarray = field(default=None)

    def __post_init__(self):
        self.position = self.start.copy()
        d = self.end - self.start
        self._direction = d / max(float(np.linalg.norm(d)), 1e-9)
        self.heading = math.atan2(float(d[1]), float(d[0]))

    @property
    def speed(self) -> float:
        return self.cruise_speed if self.state == CROSSING else 0.0

    @property
    def velocity(self) -> np.ndarray:
        return self._direction * self.speed

    @property
    def diagonal(self) -> float:
        return math.hypot(self.LENGTH, self.WIDTH)

    @property
    def present(self) -> bool:
        return self.state != GONE

    def update(self, progress: float, dt: float) -> None:
        """Start when the ego's route progress reaches the trigger; walk ``dt``; leave at the far side."""
        if self.state == WAITING and progress >= self.trigger_s:
            self.state = CROSSING
        if self.state != CROSSING:
            return
        left = float(np.linalg.norm(self.end - self.position))
        step = self.cruise_speed * dt
        if step >= left:
            self.position = self.end.copy()
            self.state = GONE
        else:
            self.position = self.position + self._direction * step

    def polygon(self) -> np.ndarray:
        """Closed [5, 2] outline, as highway-env's ``Vehicle.polygon``."""
        half = np.array([[-1, -1], [-1, 1], [1, 1], [1, -1]]) * np.array([self.LENGTH, self.WIDTH]) / 2.0
        c, s = math.cos(self.heading), math.sin(self.heading)
        points = half @ np.array([[c, s], [-s, c]]) + self.position
        return np.vstack([points, points[:1]])

    def box(self) -> BoxActor:
        return BoxActor(self.actor_id, float(self.position[0]), float(self.position[1]), self.heading, self.LENGTH,
                        self.WIDTH, self.HEIGHT, 1 if self.kind == "pedestrian" else 0, colour=tuple(self.colour))


def spawn_crossings(crossings, route: RoutePath) -> list[CrossingActor]:
    """The actors of a route spec's ``crossings`` (dicts: kind, route_s, side +1 from the right / -1 from the left,
    start_offset_m, speed_mps, trigger_m, length_m, width_m, height_m, colour)."""
    actors = []
    for k, c in enumerate(crossings):
        kind = str(c["kind"])
        if kind not in KINDS:
            raise ValueError(f"crossing kind {kind!r}; known: {KINDS}")
        i = route.at(float(c["route_s"]))
        h = float(route.heading[i])
        right = np.array([-math.sin(h), math.cos(h)])  # the world frame has CARLA's handedness
        side, offset = float(c["side"]), float(c["start_offset_m"])
        centre = route.points[i]
        actors.append(CrossingActor(
            ACTOR_ID_BASE + k, kind, centre + side * offset * right, centre - side * offset * right,
            float(c["speed_mps"]), float(c["route_s"]) - float(c["trigger_m"]), float(c["length_m"]),
            float(c["width_m"]), float(c["height_m"]), tuple(int(v) for v in c["colour"])))
    return actors
