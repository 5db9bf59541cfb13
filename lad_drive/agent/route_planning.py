"""Target point and navigation instructions along a leaderboard route (for the CARLA adapter).

CARLA hands a sensor-only agent its route as GNSS points with RoadOptions; LMDrive's agent derives a target
point and language instructions from it. These two small planners do the same in the project's units (LMDrive
GNSS metres, RoadOption 1..6) so the adapter can build the same ``Observation`` the embedded world produces.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from lad_drive.constants import LATERAL_ACTIONS
from lad_drive.data.instructions import InstructionTable
from lad_drive.errors import ConfigError

LANE_FOLLOW = "LANEFOLLOW"


def road_option_name(option: object) -> str:
    """RoadOption (enum, int 1..6 or name) → name; VOID/unknown → LANEFOLLOW (nothing to announce)."""
    value = getattr(option, "value", option)
    if isinstance(value, str):
        name = value.split(".")[-1].upper()
        return name if name in LATERAL_ACTIONS else LANE_FOLLOW
    try:
        index = int(value) - 1
    except (TypeError, ValueError):
        return LANE_FOLLOW
    return LATERAL_ACTIONS[index] if 0 <= index < len(LATERAL_ACTIONS) else LANE_FOLLOW


class RouteTargetPlanner:
    """The route point the car should head for: the next point after the last one reached.

    A point counts as reached once the car is within ``min_distance_m`` of it; only points within
    ``max_distance_m`` of route length ahead are considered, so a route that loops back is not cut short.
    """

    def __init__(self, points: np.ndarray, min_distance_m: float, max_distance_m: float):
        self.points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if len(self.points) == 0:
            raise ValueError("route planner: the route has no points")
        self.min_distance_m = float(min_distance_m)
        self.max_distance_m = float(max_distance_m)
        self.index = 0
        steps = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        self.cumulative = np.concatenate([[0.0], np.cumsum(steps)])

    def step(self, position: Sequence[float]) -> np.ndarray:
        position = np.asarray(position, dtype=np.float64)
        start = self.index
        for i in range(start + 1, len(self.points)):
            if self.cumulative[i] - self.cumulative[start] > self.max_distance_m:
                break
            if np.linalg.norm(self.points[i] - position) <= self.min_distance_m:
                self.index = i
        return self.points[min(self.index + 1, len(self.points) - 1)]


class RouteInstructionPlanner:
    """Instruction of the upcoming manoeuvre: announced ``announce_distance_m`` ahead, held until it ends.

    Each instruction segment is rendered once (seeded paraphrase), so the text changes only when the
    manoeuvre changes — which is when the agent resets its history.
    """

    def __init__(self, options: Sequence[object], cumulative_m: np.ndarray, cfg: Mapping,
                 table: InstructionTable | None = None):
        try:
            self.announce_m = float(cfg["announce_distance_m"])
            ids = {str(k): int(v) for k, v in dict(cfg["ids"]).items()}
            seed = int(cfg["seed"])
        except KeyError as exc:
            raise ConfigError(f"agent.carla.instructions.{exc.args[0]} is missing (conf/agent/carla.yaml)") from None
        missing = [a for a in LATERAL_ACTIONS if a not in ids]
        if missing:
            raise ConfigError(f"agent.carla.instructions.ids lacks {missing}")
        self.ids = ids
        self.table = table or InstructionTable.load()
        self.rng = np.random.default_rng(seed)
        self.cumulative = np.asarray(cumulative_m, dtype=np.float64)
        names = [road_option_name(o) for o in options]
        self.segments: list[tuple[int, int, str]] = []  # (first index, last index, action) of manoeuvres
        start = 0
        for i in range(1, len(names) + 1):
            if i == len(names) or names[i] != names[start]:
                if names[start] != LANE_FOLLOW:
                    self.segments.append((start, i - 1, names[start]))
                start = i
        self._texts: dict[tuple, str] = {}

    def current(self, index: int) -> tuple[int, str]:
        """(instruction id, text) at route point ``index``."""
        here = self.cumulative[min(index, len(self.cumulative) - 1)]
        key: tuple = (LANE_FOLLOW, len(self.segments))
        for number, (first, last, action) in enumerate(self.segments):
            if index <= last:
                key = (action, number) if self.cumulative[first] - here <= self.announce_m else (LANE_FOLLOW, number)
                break
        instruction_id = self.ids[key[0]]
        if key not in self._texts:
            self._texts[key] = self.table.render(instruction_id, [], self.rng)
        return instruction_id, self._texts[key]
