"""Seeded route suites: LangAuto-like ``tiny`` / ``short`` / ``long`` tracks and the ``crossroads`` triplets.

A route is a chain of road pieces drawn from ``sim.suites.piece_weights``; pieces that would drive over an earlier
piece are redrawn, and the route is redrawn until its length fits the suite's range. Everything is a pure function
of (suite, seed, index), so the same call gives the same routes on every machine.
"""

from __future__ import annotations

import math

import numpy as np

from lad_drive.errors import ConfigError
from lad_drive.seeding import stable_seed
from lad_drive.sim.config import as_sim_config
from lad_drive.sim.scene import build_piece, compose_pose, piece_footprint
from lad_drive.sim.types import ModuleSpec, RouteSpec

LENGTH_SUITES = ("tiny", "short", "long")
# ``train``: what `lad-data synth` collects by default. Its routes come from their own seed stream (the suite name
# is part of every route's seed), so no training route is ever a route of an evaluation suite, whatever the seeds.
SUITES = (*LENGTH_SUITES, "crossroads", "train")
FOOTPRINT_CELL_M = 8.0


def _rng(*parts) -> np.random.Generator:
    return np.random.default_rng(stable_seed(repr(parts)))


def _suite_cfg(cfg, name: str):
    if name not in SUITES or name not in cfg.suites:
        raise ConfigError(f"unknown suite {name!r}; available: {', '.join(SUITES)} (sim.suites)")
    return cfg.suites[name]


def _draw_piece(rng: np.random.Generator, cfg, first: bool) -> ModuleSpec:
    weights = {k: float(v) for k, v in cfg.suites.piece_weights.items()}
    kinds = sorted(weights)
    p = np.array([weights[k] for k in kinds])
    kind = kinds[int(rng.choice(len(kinds), p=p / p.sum()))]
    if kind == "straight":
        sc = cfg.suites.straight
        length = float(rng.uniform(*sc.length_m))
        lanes = int(rng.integers(int(sc.lanes[0]), int(sc.lanes[1]) + 1))
        lane_in = int(rng.integers(lanes))
        lane_out = lane_in
        change_len = float(cfg.world.road.lane_change_length_m)
        if lanes > 1 and rng.random() < float(sc.lane_change_prob) and length > change_len + 25.0:
            lane_out = lane_in + int(rng.choice([-1, 1]))
            if not 0 <= lane_out < lanes:
                lane_out = lane_in - (lane_out - lane_in)
        change_at = float(rng.uniform(15.0, length - change_len - 8.0)) if lane_out != lane_in else 0.0
        return ModuleSpec("straight", {"length": round(length, 2), "lanes": lanes, "lane_in": lane_in,
                                       "lane_out": lane_out, "change_at": round(change_at, 2)})
    if kind == "intersection":
        return ModuleSpec("intersection", {"turn": str(rng.choice(["L", "S", "R"])),
                                           "lights": bool(rng.random() < float(cfg.suites.traffic_light_prob))})
    if kind == "tjunction":
        return ModuleSpec("tjunction", {"turn": str(rng.choice(["L", "R"]))})
    return ModuleSpec("roundabout", {"exit": int(rng.integers(1, 4))})


def _route_length(modules: list[ModuleSpec], road) -> float:
    total = 0.0
    for k, m in enumerate(modules):
        pts = build_piece(k, m, road).route_points
        total += float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
    return total


def _draw_modules(rng: np.random.Generator, cfg, count: int) -> list[ModuleSpec]:
    """Up to ``count`` pieces, none overlapping a non-adjacent earlier piece."""
    road = cfg.world.road
    modules: list[ModuleSpec] = []
    footprints: list[set] = []
    pose = (0.0, 0.0, 0.0)
    attempts = int(cfg.suites.max_attempts)
    while len(modules) < count:
        for _ in range(attempts):
            module = _draw_piece(rng, cfg, first=not modules)
            piece = build_piece(len(modules), module, road)
            cells = piece_footprint(piece, pose, FOOTPRINT_CELL_M)
            earlier = set().union(*footprints[:-1]) if len(footprints) > 1 else set()
            if not cells & earlier:
                break
        else:
            return modules
        modules.append(module)
        footprints.append(cells)
        pose = compose_pose(pose, piece.exit_pose)
    return modules


def make_route(suite: str, seed: int, index: int, cfg=None) -> RouteSpec:
    """Route ``index`` of ``suite`` for ``seed``."""
    cfg = as_sim_config(cfg)
    sc = _suite_cfg(cfg, suite)
    if suite == "crossroads":
        return _crossroads_route(sc, cfg, seed, index)
    rng = _rng("route", suite, seed, index)
    lo, hi = (float(v) for v in sc.length_m)
    best, best_err = None, math.inf
    for _ in range(int(cfg.suites.max_attempts)):
        count = int(rng.integers(int(sc.modules[0]), int(sc.modules[1]) + 1))
        modules = _draw_modules(rng, cfg, count)
        length = _route_length(modules, cfg.world.road)
        err = max(lo - length, length - hi, 0.0)
        if err < best_err:
            best, best_err = modules, err
        if err == 0.0:
            break
    return _finish(suite, seed, index, tuple(best), sc, cfg, rng, family="mixed")


def _finish(suite, seed, index, modules, sc, cfg, rng, family, scene_seed=None) -> RouteSpec:
    towns = [int(t) for t in cfg.suites.towns]
    w_lo, w_hi = (int(v) for v in cfg.suites.weathers)
    d_lo, d_hi = (float(v) for v in sc.traffic_density)
    return RouteSpec(
        route_id=f"{suite}_{seed}_{index:04d}",
        suite=suite,
        modules=modules,
        scene_seed=int(scene_seed if scene_seed is not None else stable_seed(suite, seed, index, sep="/", mask=0xFFFFFFFF)),
        town_id=towns[int(rng.integers(len(towns)))],
        weather_id=int(rng.integers(w_lo, w_hi + 1)),
        traffic_density=round(float(rng.uniform(d_lo, d_hi)), 3),
        family=family,
    )


def _crossroads_route(sc, cfg, seed: int, index: int) -> RouteSpec:
    """Triplets: the same straight approach, 4-way intersection and traffic, instructed L / S / R."""
    scene, turn = divmod(index, 3)
    rng = _rng("crossroads", seed, scene)
    approach = ModuleSpec("straight", {"length": round(float(rng.uniform(30.0, 45.0)), 2), "lanes": 1,
                                       "lane_in": 0, "lane_out": 0, "change_at": 0.0})
    modules = (approach, ModuleSpec("intersection", {"turn": "LSR"[turn]}))
    spec = _finish("crossroads", seed, scene, modules, sc, cfg, rng, family="crossroads",
                   scene_seed=stable_seed("crossroads", seed, scene, sep="/", mask=0xFFFFFFFF))
    return RouteSpec(f"crossroads_{seed}_{scene:03d}_{'LSR'[turn]}", spec.suite, spec.modules, spec.scene_seed,
                     spec.town_id, spec.weather_id, spec.traffic_density, spec.family)


def load_suite(name: str, seed: int = 0, cfg=None, num_routes: int | None = None) -> list[RouteSpec]:
    """The routes of suite ``name`` (``sim.suites.<name>.num_routes`` unless ``num_routes`` is given)."""
    cfg = as_sim_config(cfg)
    sc = _suite_cfg(cfg, name)
    n = int(sc.num_routes if num_routes is None else num_routes)
    if n < 1:
        raise ConfigError(f"suite {name}: the number of routes must be >= 1, got {n}")
    return [make_route(name, seed, i, cfg) for i in range(n)]
