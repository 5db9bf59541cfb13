"""Where the closed loop's collisions happen: for every collision in leaderboard results files, the route point
nearest to it — inside a junction or not, its RoadOption, how far off the route the car was, on which side.

    python scripts/infraction_sites.py docs/results/safety_brake/seed42/token_tiny_seed1005.json ...

Why: DS is lost mostly to layout collisions (docs/results.md §15: 150 in 192 validation routes); whether they
happen on open road or in junctions, and on the inside or the outside of a turn, says which fix can help
(§17: two thirds inside junctions, most of the turns' on the outside of the turn — the car turns too little).
The routes are rebuilt from each record's ``route_id`` (``SUITE_SEED_INDEX``), so only embedded suites work.
"""

from __future__ import annotations

import argparse
import collections
import json
import re

import numpy as np

from lad_drive.constants import LATERAL_ACTIONS, road_option_to_lateral_action
from lad_drive.sim.config import as_sim_config, plain_config
from lad_drive.sim.scene import build_scene
from lad_drive.sim.suites import load_suite

AT = re.compile(r"x=(-?[\d.]+), y=(-?[\d.]+)")
KINDS = ("collisions_layout", "collisions_vehicle")


def collision_sites(paths: list[str]) -> list[dict]:
    """One row per collision of the files' records: kind, junction flag, RoadOption, distance to the route and
    side (+ left of the route's heading), distance along the route to the nearest junction point."""
    road = plain_config(as_sim_config(None)).world.road
    routes: dict[str, object] = {}
    rows = []
    for path in paths:
        with open(path) as handle:
            records = json.load(handle)["_checkpoint"]["records"]
        for rec in records:
            route_id = rec["route_id"]
            if route_id not in routes:
                suite, seed, _ = route_id.rsplit("_", 2)
                for spec in load_suite(suite, seed=int(seed)):
                    routes[spec.route_id] = build_scene(spec, road).route
            route = routes[route_id]
            junction_s = route.s[route.junction]
            for kind in KINDS:
                for message in rec["infractions"].get(kind, []):
                    where = AT.search(message)
                    point = np.array([float(where.group(1)), float(where.group(2))])
                    i = int(np.argmin(np.linalg.norm(route.points - point, axis=1)))
                    offset = point - route.points[i]
                    side = route.left_offset(point, i)
                    rows.append({"kind": kind, "junction": bool(route.junction[i]), "option": int(route.options[i]),
                                 "distance_m": float(np.linalg.norm(offset)), "side_m": side,
                                 "to_junction_m": float(np.min(np.abs(junction_s - route.s[i])))
                                 if len(junction_s) else float("inf"),
                                 "route_fraction": float(route.s[i] / route.length)})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("results", nargs="+", help="leaderboard results files (lad-eval closed-loop --out)")
    args = parser.parse_args()
    rows = collision_sites(args.results)
    for kind in KINDS:
        sel = [r for r in rows if r["kind"] == kind]
        print(f"\n{kind}: {len(sel)} in {len(args.results)} files")
        if not sel:
            continue
        near = sum(r["to_junction_m"] <= 10.0 for r in sel)
        print(f"  inside a junction {sum(r['junction'] for r in sel)}, within 10 m of one {near}; "
              f"distance to the route median {np.median([r['distance_m'] for r in sel]):.1f} m")
        print(f"  {'RoadOption':<16} {'count':>5} {'left of route':>13} {'right':>5} {'median |offset| m':>17}")
        for option, count in sorted(collections.Counter(r["option"] for r in sel).items()):
            sides = np.array([r["side_m"] for r in sel if r["option"] == option])
            name = LATERAL_ACTIONS[road_option_to_lateral_action(option)] if option > 0 else str(option)
            print(f"  {name:<16} {count:>5} {int((sides > 0).sum()):>13} "
                  f"{int((sides < 0).sum()):>5} {np.median(np.abs(sides)):>17.1f}")


if __name__ == "__main__":
    main()
