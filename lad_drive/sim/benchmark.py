"""Opt-in benchmark tracks (``conf/benchmark/default.yaml``): LangAuto-sized, notice and misleading tracks.

A track takes its routes from one of the embedded length suites (``base``) with the track's own ``seed``, so its
route ids (``<track>_v<version>_<index>``) do not depend on a run's seed; it may add crossing pedestrians and
cyclists (``RouteSpec.crossings``) with their notices, or misleading instructions (``RouteSpec.misleading``).
Everything is a pure function of (config, track, index). The config is read here, not composed into ``sim``, so the
default world tree, the default suites and every file that records them stay as they were.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from lad_drive.config import load_group
from lad_drive.errors import ConfigError
from lad_drive.seeding import stable_seed
from lad_drive.sim.config import as_sim_config, plain_config
from lad_drive.sim.navigation import NOTICE_CROSSING
from lad_drive.sim.suites import SUITES, load_suite, make_route
from lad_drive.sim.types import RouteSpec

BENCHMARK_CONFIG = "default"


def load_benchmark_config(name_or_path: str | Path = BENCHMARK_CONFIG, overrides: dict | None = None):
    """``conf/benchmark/<name>.yaml`` (or a YAML path) with ``overrides`` (a nested mapping) merged on top."""
    return plain_config(load_group("benchmark", name_or_path, overrides, base=None))


def track_names(bench=None) -> list[str]:
    bench = bench if bench is not None else load_benchmark_config()
    return list(bench.tracks)


def is_track(name: str, bench=None) -> bool:
    try:
        return name in track_names(bench)
    except ConfigError:
        return False


def load_routes(name: str, seed: int = 0, cfg=None, num_routes: int | None = None) -> list[RouteSpec]:
    """``lad_drive.sim.load_suite``: the routes of suite ``name`` for ``seed`` (``lad_drive.sim.suites``) or, for a
    benchmark track's name, that track's routes (which do not depend on ``seed``)."""
    if name not in SUITES and is_track(name):
        return load_track(name, cfg, num_routes)
    return load_suite(name, seed, cfg, num_routes)


def load_track(name: str, cfg=None, num_routes: int | None = None, bench=None) -> list[RouteSpec]:
    """The routes of benchmark track ``name`` (``tracks.<name>.num_routes`` unless ``num_routes``)."""

    bench = bench if bench is not None else load_benchmark_config()
    if name not in bench.tracks:
        raise ConfigError(f"unknown benchmark track {name!r}; available: {', '.join(bench.tracks)}")
    sim_cfg = as_sim_config(cfg)
    track = bench.tracks[name]
    n = int(track.num_routes if num_routes is None else num_routes)
    if n < 1:
        raise ConfigError(f"track {name}: the number of routes must be >= 1, got {n}")
    routes = []
    for index in range(n):
        base = make_route(str(track.base), int(bench.seed), index, sim_cfg)
        spec = dataclasses.replace(base, route_id=f"{name}_v{int(bench.version)}_{index:04d}", suite=name)
        if track.get("misleading"):
            spec = dataclasses.replace(spec, misleading={"probability": float(bench.misleading.probability),
                                                         "steps": int(bench.misleading.steps)})
        if track.get("crossings"):
            rng = np.random.default_rng(stable_seed(repr(("crossings", name, int(bench.version), int(bench.seed),
                                                          index))))
            spec = dataclasses.replace(spec, crossings=draw_crossings(spec, sim_cfg, bench, rng,
                                                                      notices=bool(track.get("notices"))))
        routes.append(spec)
    return routes


def draw_crossings(spec: RouteSpec, sim_cfg, bench, rng: np.random.Generator, notices: bool) -> tuple[dict, ...]:
    """Crossing events for ``spec``: mid-block places on its route (away from junctions and its ends), each a
    pedestrian or a cyclist from a random side, timed by ``conflict_speed_mps``; with ``notices`` a notice each."""
    from lad_drive.sim.scene import build_scene

    route = build_scene(spec, sim_cfg.world.road).route
    cc = bench.crossings
    lo, hi = float(cc.min_s_m), route.length - float(cc.end_margin_m)
    clearance = float(cc.junction_clearance_m)
    junction_s = route.s[route.junction]
    count = int(rng.integers(int(cc.per_route[0]), int(cc.per_route[1]) + 1))
    out: list[dict] = []
    for _ in range(count):
        if hi <= lo:
            break
        s = float(rng.uniform(lo, hi))
        kind = "cyclist" if rng.random() < float(cc.cyclist_prob) else "pedestrian"
        kc = cc[kind]
        speed = float(rng.uniform(*kc.speed_mps))
        side = 1 if rng.random() < 0.5 else -1
        if (len(junction_s) and np.min(np.abs(junction_s - s)) < clearance) or \
                any(abs(s - c["route_s"]) < float(cc.min_spacing_m) for c in out):
            continue  # the draws above are made either way, so one rejection does not shift the next event
        offset = float(kc.start_offset_m)
        crossing = {"kind": kind, "route_s": round(s, 2), "side": side, "start_offset_m": offset,
                    "speed_mps": round(speed, 3),
                    "trigger_m": round(float(bench.conflict_speed_mps) * offset / speed, 2),
                    "length_m": float(kc.length_m), "width_m": float(kc.width_m), "height_m": float(kc.height_m),
                    "colour": [int(v) for v in kc.colour]}
        if notices:
            crossing["notice"] = {"instruction_id": NOTICE_CROSSING[kind][1], "ticks": int(bench.notice.ticks),
                                  "lead_m": round(crossing["trigger_m"] + float(bench.notice.before_trigger_m), 2)}
        out.append(crossing)
    return tuple(sorted(out, key=lambda c: c["route_s"]))
