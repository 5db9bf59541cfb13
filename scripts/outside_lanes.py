"""Where the car drives outside its route lanes, and whether it comes back: one row per stretch outside.

The leaderboard multiplies a route's score by (1 - share of the route driven outside its lanes), so this share
is a penalty on its own, next to the collisions `scripts/infraction_sites.py` places. A stretch ("episode") starts
where the car's centre leaves the route's lanes (`world.raster.route_lanes`: the lanes of the route's roads in the
driving direction, junction areas, with the world's lane tolerance) and ends where it is back in them, or at the
end of the route. Each episode is keyed by where it started (inside a junction, within ``--near-m`` of one along
the route, or on open road), its side of the route (median offset, + = left) and whether the car came back.

    python scripts/outside_lanes.py outputs/tiny/on_policy/round2/run/checkpoints/last.ckpt --seeds 1001 1002

Drives as `lad-eval closed-loop --workers 1` does (one torch thread; the same agent config, routes and noise
seeds). Needs SDL_VIDEODRIVER=offscreen on a headless machine. Used for docs/results.md §30.
"""

from __future__ import annotations

import argparse
import collections
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Episode:
    route: str
    start: str  # "junction", "near" or "open"
    distance_m: float = 0.0
    offsets: list[float] = field(default_factory=list)
    came_back: bool = False

    @property
    def side(self) -> str:
        return "left" if float(np.median(self.offsets)) > 0 else "right"


def episodes(route: str, ticks: list[tuple[float, str, bool, float]]) -> list[Episode]:
    """The stretches outside the route's lanes of one drive; ``ticks``: (distance driven this tick, place,
    outside, offset from the route), in driving order."""
    found: list[Episode] = []
    current: Episode | None = None
    for step, place, outside, offset in ticks:
        if outside:
            if current is None:
                current = Episode(route, place)
            current.distance_m += step
            current.offsets.append(offset)
        elif current is not None:
            current.came_back = True
            found.append(current)
            current = None
    return found + ([current] if current is not None else [])


def summary(found: list[Episode], long_m: float) -> list[tuple[tuple[str, str, str, str], int, float]]:
    """(start, side, came back or not, long or short) → (count, metres), most metres first."""
    rows: dict[tuple[str, str, str, str], list] = collections.defaultdict(lambda: [0, 0.0])
    for e in found:
        key = (e.start, e.side, "back in lane" if e.came_back else "until the route ends",
               f"> {long_m:g} m" if e.distance_m > long_m else "short")
        rows[key][0] += 1
        rows[key][1] += e.distance_m
    return sorted(((k, n, d) for k, (n, d) in rows.items()), key=lambda row: -row[2])


def drive(world, agent, route, noise_seed: int, near_m: float) -> tuple[list, float]:
    """Drive one route with the agent; the per-tick samples :func:`episodes` reads, and the metres driven."""
    obs = world.reset(route)
    agent.reset(noise_seed)
    path = world.scene.route
    junction_s = path.s[np.flatnonzero(path.junction)]
    ticks, last, done = [], None, False
    while not done and world.tick < world.max_ticks():
        obs, done = world.step(agent.step(obs, timestamp=obs.tick * world.tick_s))
        xy = np.array(world.ego.position, dtype=np.float64)
        step = 0.0 if last is None else float(np.linalg.norm(xy - last))
        last = xy
        i = path.at(world.progress)
        near = len(junction_s) and float(np.min(np.abs(junction_s - world.progress))) < near_m
        place = "junction" if path.junction[i] else "near" if near else "open"
        outside = not world.raster.lookup(world.raster.route_lanes, xy[None])[0]
        ticks.append((step, place, outside, path.left_offset(xy, i)))
    return ticks, sum(t[0] for t in ticks)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--suite", default="tiny")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1001], help="suite seeds (routes and noise)")
    parser.add_argument("--near-m", type=float, default=10.0, help="'near' a junction: this close along the route")
    parser.add_argument("--long-m", type=float, default=20.0, help="an episode longer than this is 'long'")
    args = parser.parse_args()

    import torch

    from lad_drive.agent.config import as_agent_config
    from lad_drive.agent.loading import build_agent
    from lad_drive.eval.closed_loop import route_noise_seed, sim_config, suite_routes
    from lad_drive.sim import EmbeddedWorld

    torch.set_num_threads(1)  # as lad-eval closed-loop's workers
    sim_cfg = sim_config(None)
    world = EmbeddedWorld(sim_cfg)
    agent = build_agent(args.checkpoint, as_agent_config(None), None)
    found, driven, routes = [], 0.0, 0
    for seed in args.seeds:
        for route in suite_routes(args.suite, seed, sim_cfg, None):
            ticks, metres = drive(world, agent, route, route_noise_seed(seed, route.route_id), args.near_m)
            found += episodes(route.route_id, ticks)
            driven += metres
            routes += 1
    outside = sum(e.distance_m for e in found)
    print(f"{routes} routes, {driven:.0f} m driven, {outside:.0f} m outside the route's lanes "
          f"({100 * outside / max(driven, 1e-9):.1f} %), {len(found)} episodes")
    print(f"{'started':<9} {'side':<6} {'ended':<21} {'length':<8} {'n':>4} {'metres':>7} {'share':>6}")
    for (start, side, ended, length), n, metres in summary(found, args.long_m):
        print(f"{start:<9} {side:<6} {ended:<21} {length:<8} {n:4d} {metres:7.0f} {100 * metres / outside:5.1f}%")


if __name__ == "__main__":
    main()
