"""The expert's path from wherever the car is now: the DAgger label of a tick the learner drove.

A learner's tick has no expert future in the recording (the car drove on under the learner), so packing drops
its supervision. DAgger (Ross et al., 2011) asks the expert what it *would* do from the learner's state: here the
expert drives a copy of the ego for the label horizon from the current pose, speed and controller state, and its
positions at the waypoint offsets are the frame's label. Only the ego is copied: other vehicles move on at their
current velocity (a lead car keeps its speed, as the expert's own hazard prediction assumes), lights follow their
clock, and the world itself is never touched, so a drive is the same with or without the labels.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from lad_drive.constants import WAYPOINT_FRAME_OFFSETS
from lad_drive.data.frames import carla_world_to_gps


@dataclass
class _Ghost:
    """Another road user seen by the expert during a rollout: where it is, moving on at its current velocity."""

    position: np.ndarray
    velocity: np.ndarray
    speed: float
    actor_id: int
    LENGTH: float  # noqa: N815 -- the name highway-env's vehicles use, which the expert reads

    @classmethod
    def of(cls, actor) -> _Ghost:
        velocity = np.asarray(getattr(actor, "velocity", np.zeros(2)), dtype=np.float64)[:2].copy()
        return cls(np.asarray(actor.position, dtype=np.float64)[:2].copy(), velocity,
                   float(getattr(actor, "speed", np.hypot(*velocity))), int(actor.actor_id),
                   float(getattr(actor, "LENGTH", 0.0)))


def expert_future(world, offsets: tuple[int, ...] = WAYPOINT_FRAME_OFFSETS) -> np.ndarray:
    """``[len(offsets), 2]`` GNSS (gps_x, gps_y, like the measurements' own) of the ego after ``offsets`` ticks
    of the expert driving from the current state; NaN from the tick the route is completed on."""
    cfg, route = world.cfg, world.scene.route
    ego = copy.copy(world.ego)  # never added to the road's vehicles
    ego.position = np.array(world.ego.position, dtype=np.float64)
    ego.road = None  # no lane look-up after each step (the expert steers by the route, not the lane)
    expert = copy.copy(world.expert())
    expert.pid = copy.deepcopy(world.expert().pid)  # the world's own controller state stays as it is
    others = [_Ghost.of(v) for v in world.traffic + world._present_crossers()]
    window = float(cfg.world.infractions.route_search_window_m)
    finish_s = float(cfg.world.infractions.completion_threshold_pct) / 100.0 * route.length
    affect_m = float(cfg.world.traffic_lights.affect_distance_m)
    progress, game_time = float(world.progress), float(world.monitor.game_time)
    out = np.full((len(offsets), 2), np.nan)
    wanted = {int(k): i for i, k in enumerate(offsets)}
    for tick in range(1, max(wanted) + 1):
        if progress >= finish_s:
            break
        light = world.lights.next_on_route(progress, affect_m)
        light_ahead = None if light is None else (light.light_id, float(light.route_s),
                                                  world.lights.state(light, game_time))
        ego.apply(expert.act(ego.position, float(ego.heading), float(ego.speed), progress, others, light_ahead))
        for _ in range(world.substeps):
            ego.step(world.dt)
            for ghost in others:
                ghost.position = ghost.position + ghost.velocity * world.dt
        game_time += world.tick_s
        s, _ = route.project(ego.position, progress, window)
        progress = max(progress, s)
        if tick in wanted:
            out[wanted[tick]] = [float(v) for v in carla_world_to_gps(*ego.position[:2])]
    return out
