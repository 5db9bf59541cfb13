"""Leaderboard-1.0 style infraction detection for the embedded world.

Raw events with LB1.0 messages and keys; turning them into scores and results files is ``lad_drive.eval``'s job.
The embedded world has no stop signs, so that list stays empty (the key exists); pedestrians exist only on the
benchmark tracks with crossings (``lad_drive.sim.walkers``); red lights are checked by the world, which knows the
light states (``red_light``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from highway_env import utils as hw_utils

from lad_drive.constants import LB1_INFRACTION_KEYS
from lad_drive.sim.raster import MapRaster
from lad_drive.sim.scene import RoutePath

INFRACTION_KEYS = LB1_INFRACTION_KEYS  # the leaderboard-1.0 record keys (lad_drive/constants.py)
STATUS_COMPLETED = "Completed"
STATUS_DEVIATED = "Failed - Agent deviated from the route"
STATUS_TIMEOUT = "Failed - Agent timed out"
STATUS_BLOCKED = "Failed - Agent got blocked"
STATUS_FAILED = "Failed"
LAYOUT_ID = -1


def _at(xy) -> str:
    return f"(x={float(xy[0]):.3f}, y={float(xy[1]):.3f}, z=0.000)"


@dataclass
class InfractionMonitor:
    route: RoutePath
    raster: MapRaster
    cfg: object  # world.infractions
    dt: float
    progress: float = 0.0
    game_time: float = 0.0
    driven: float = 0.0
    outside_distance: float = 0.0
    blocked_time: float = 0.0
    status: str = "Running"
    done: bool = False
    events: list[dict] = field(default_factory=list)
    _last_contact: dict[int, float] = field(default_factory=dict)
    _last_xy: np.ndarray | None = None

    def __post_init__(self):
        self.timeout_s = (float(self.cfg.timeout_s_per_m) * self.route.length + float(self.cfg.timeout_offset_s)) \
            * float(self.cfg.max_route_time_factor)

    def update(self, ego, others: list, crossers: list = ()) -> None:
        """Advance by one world tick after the physics step; ``crossers``: crossing pedestrians / cyclists."""
        if self.done:
            return
        cfg = self.cfg
        self.game_time += self.dt
        xy = np.asarray(ego.position, dtype=np.float64)
        step = 0.0 if self._last_xy is None else float(np.linalg.norm(xy - self._last_xy))
        self._last_xy = xy.copy()
        self.driven += step
        s, dist = self.route.project(xy, self.progress, float(cfg.route_search_window_m))
        self.progress = max(self.progress, s)
        if not self.raster.lookup(self.raster.route_lanes, xy[None])[0]:
            self.outside_distance += step
        self._collisions(ego, others)
        if crossers:
            self._crossing_collisions(ego, crossers)
        if dist > float(cfg.offroad_max_m):
            self._event("route_dev", f"Agent deviated from the route at {_at(xy)}", xy)
            return self._finish(STATUS_DEVIATED)
        if self.completion >= float(cfg.completion_threshold_pct):
            return self._finish(STATUS_COMPLETED)
        if ego.speed < float(cfg.blocked_speed_mps):
            self.blocked_time += self.dt
            if self.blocked_time >= float(cfg.blocked_time_s):
                self._event("vehicle_blocked", f"Agent got blocked at {_at(xy)}", xy)
                return self._finish(STATUS_BLOCKED)
        else:
            self.blocked_time = 0.0
        if self.game_time >= self.timeout_s:
            self._event("route_timeout", "Route timeout.", xy)
            return self._finish(STATUS_TIMEOUT)

    @property
    def completion(self) -> float:
        return float(np.clip(100.0 * self.progress / max(self.route.length, 1e-6), 0.0, 100.0))

    @property
    def outside_pct(self) -> float:
        return float(np.clip(100.0 * self.outside_distance / max(self.progress, 1e-6), 0.0, 100.0)) \
            if self.outside_distance > 0 else 0.0

    def _collisions(self, ego, others) -> None:
        cooldown = float(self.cfg.collision_cooldown_s)
        ego_poly = ego.polygon()
        for v in self._new_contacts(ego, ego_poly, others, cooldown):
            self._event("collisions_vehicle",
                        f"Agent collided against object with type=vehicle.embedded.idm and id={int(v.actor_id)} "
                        f"at {_at(ego.position)}", ego.position, other=int(v.actor_id))
        corners = ego_poly[:4]
        if not self.raster.lookup(self._layout_mask, corners).all() and self._new_contact(LAYOUT_ID, cooldown):
            self._event("collisions_layout",
                        f"Agent collided against object with type=static.roadedge and id={LAYOUT_ID} "
                        f"at {_at(ego.position)}", ego.position, other=LAYOUT_ID)

    def _crossing_collisions(self, ego, crossers) -> None:
        """Contacts with crossing actors: a pedestrian is LB1.0's ``collisions_pedestrian`` (x 0.50), a cyclist —
        a vehicle in CARLA — ``collisions_vehicle`` (x 0.60)."""
        from lad_drive.sim.walkers import CARLA_TYPES, COLLISION_KEYS

        for a in self._new_contacts(ego, ego.polygon(), crossers, float(self.cfg.collision_cooldown_s)):
            self._event(COLLISION_KEYS[a.kind],
                        f"Agent collided against object with type={CARLA_TYPES[a.kind]} and id={int(a.actor_id)} "
                        f"at {_at(ego.position)}", ego.position, other=int(a.actor_id))

    def _new_contacts(self, ego, ego_poly, actors, cooldown: float):
        """The actors whose polygon the ego's touches now and that it had not touched within ``cooldown``."""
        for a in actors:
            if np.linalg.norm(a.position - ego.position) > (ego.diagonal + a.diagonal) / 2.0:
                continue
            hit, _, _ = hw_utils.are_polygons_intersecting(ego_poly, a.polygon(), np.zeros(2), np.zeros(2))
            if hit and self._new_contact(int(a.actor_id), cooldown):
                yield a

    @property
    def _layout_mask(self) -> np.ndarray:
        if not hasattr(self, "_dilated"):
            import cv2

            r = max(1, int(round(float(self.cfg.layout_margin_m) * self.raster.px_per_m)))
            kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
            self._dilated = cv2.dilate(self.raster.drivable, kernel)
        return self._dilated

    def red_light(self, light_id: int, xy) -> None:
        """The ego crossed the stop line of ``light_id`` while it was red (counted; the route goes on)."""
        if not self.done:
            self._event("red_light", f"Agent ran a red light {int(light_id)} at {_at(xy)}", xy, other=int(light_id))

    def _new_contact(self, other: int, cooldown: float) -> bool:
        last = self._last_contact.get(other)
        self._last_contact[other] = self.game_time
        return last is None or self.game_time - last > cooldown

    def _event(self, key: str, message: str, xy, **extra) -> None:
        self.events.append({"key": key, "message": message, "game_time": round(self.game_time, 3),
                            "x": float(xy[0]), "y": float(xy[1]), **extra})

    def _finish(self, status: str) -> None:
        self.status = status
        self.done = True

    def stop(self) -> None:
        """End the route from outside (e.g. the caller's tick budget); an unfinished route is a failure."""
        if not self.done:
            self._finish(STATUS_FAILED)

    def record(self, route_id: str) -> dict:
        infractions = {k: [] for k in INFRACTION_KEYS}
        for e in self.events:
            infractions[e["key"]].append(e["message"])
        if self.outside_distance > 0:
            infractions["outside_route_lanes"].append(
                f"Agent went outside its route lanes for about {self.outside_distance:.3f} meters "
                f"({self.outside_pct:.2f}% of the completed route)")
        return {
            "route_id": route_id,
            "status": self.status if self.done else "Running",
            "infractions": infractions,
            "events": list(self.events),
            "route_completion": round(self.completion, 4),
            "route_length": round(self.route.length, 3),
            "duration_game": round(self.game_time, 3),
            "driven_distance": round(self.driven, 3),
            "outside_route_lanes_pct": round(self.outside_pct, 4),
            "timeout_s": round(self.timeout_s, 3),
        }
