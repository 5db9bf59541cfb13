"""The privileged expert as a row: it drives the same routes as a model, through the same world and scorer.

Its DS / RC / IS is the ceiling of the embedded benchmark (what a perfect imitation of the demonstrations would
score), printed next to every model; it is also the check that the routes themselves are drivable.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from lad_drive.eval.closed_loop import EMBEDDED_SENSORS, outcome_from_world_record, sim_config, suite_routes
from lad_drive.eval.leaderboard import results_document, route_record, write_results


def run_expert_suite(suite: str = "tiny", seed: int = 0, out_path: str | Path | None = None, cfg: Any = None,
                     max_routes: int | None = None, progress: bool = True) -> dict:
    """Drive ``suite`` (seeded as a model's run) with the expert; return (and write) the results document."""
    from lad_drive.sim import EmbeddedWorld

    sim_cfg = sim_config(cfg)
    routes = suite_routes(suite, seed, sim_cfg, max_routes)
    world = EmbeddedWorld(sim_cfg)
    extra = {"world": "embedded", "suite": suite, "seed": int(seed), "checkpoint": "<privileged expert>"}
    records: list[dict] = []
    for index, route in enumerate(tqdm(routes, desc=f"expert {suite}", unit="route", disable=not progress)):
        world.reset(route)
        started = time.perf_counter()
        done = False
        cap = world.max_ticks()
        while not done and world.tick < cap:  # privileged: no sensors are rendered
            done = world.advance(world.expert_control())
        outcome = outcome_from_world_record(world.route_record(), index, time.perf_counter() - started)
        records.append(route_record(outcome))
        document = results_document(records, len(routes), list(EMBEDDED_SENSORS), extra)
        if out_path is not None:
            write_results(Path(out_path), document)
    return document
