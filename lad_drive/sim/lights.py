"""Traffic lights of signalised 4-way intersections: a fixed two-phase cycle per junction.

Phase A (the ego's approach axis, arms 180/0) and phase B (the cross axis, arms 90/270) alternate:
green -> yellow -> red. IDM traffic has no notion of lights, so a red or yellow light is a non-colliding
highway-env ``Obstacle`` on the stop line of its lane, which IDM vehicles stop behind; the ego obeys (expert) or
runs the light (an agent), which the world scores as a red-light infraction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from highway_env.vehicle.objects import Obstacle

RED, YELLOW, GREEN = 0, 1, 2  # carla.TrafficLightState values used by LMDrive's actors_data["sta"]


@dataclass
class TrafficLight:
    light_id: int
    junction: int  # piece index
    group: int  # 0 = phase A (arms 180/0), 1 = phase B (arms 90/270)
    stop_xy: np.ndarray  # world position of the stop line on the lane centre
    heading: float  # driving direction of the controlled lane
    lane_index: tuple
    lane_width: float
    route_s: float | None = None  # arc length of the stop line on the ego route (None: not on the route)


class LightController:
    """Light states as a function of game time; one random phase offset per junction (seeded)."""

    def __init__(self, lights: list[TrafficLight], green_s: float, yellow_s: float, rng: np.random.Generator):
        self.lights = lights
        self.green_s, self.yellow_s = float(green_s), float(yellow_s)
        self.period = 2.0 * (self.green_s + self.yellow_s)
        junctions = sorted({light.junction for light in lights})
        self.offsets = {j: float(rng.uniform(0.0, self.period)) for j in junctions}
        self.obstacles: dict[int, Obstacle] = {}

    def state(self, light: TrafficLight, game_time: float) -> int:
        t = (game_time + self.offsets[light.junction]) % self.period
        if light.group == 1:
            t = (t + self.green_s + self.yellow_s) % self.period
        if t < self.green_s:
            return GREEN
        if t < self.green_s + self.yellow_s:
            return YELLOW
        return RED

    def update(self, road, game_time: float) -> None:
        """Put a stop-line obstacle on every lane whose light is not green (IDM traffic stops behind it)."""
        for light in self.lights:
            blocked = self.state(light, game_time) != GREEN
            obstacle = self.obstacles.get(light.light_id)
            if blocked and obstacle is None:
                obstacle = Obstacle(road, light.stop_xy.copy(), light.heading)
                obstacle.collidable = False
                obstacle.check_collisions = False
                obstacle.LENGTH = 0.5
                road.objects.append(obstacle)
                self.obstacles[light.light_id] = obstacle
            elif not blocked and obstacle is not None:
                road.objects.remove(obstacle)
                del self.obstacles[light.light_id]

    def next_on_route(self, progress: float, within_m: float) -> TrafficLight | None:
        """The first light on the ego route whose stop line is ahead of ``progress`` by at most ``within_m``."""
        ahead = [light for light in self.lights
                 if light.route_s is not None and progress <= light.route_s <= progress + within_m]
        return min(ahead, key=lambda light: light.route_s) if ahead else None
