"""On-policy demonstrations (DAgger-style): the trained agent drives, the expert takes over where it deviates.

A model trained on the expert's clean drives predicts well on the expert's states (docs/results.md §4: the model
predicts, the expert drives: DS 100) and badly on its own (it turns early and too shallow inside junctions, §17).
DAgger (Ross et al., 2011) trains on the states the learner reaches, labelled by the expert. Here the label of a
frame is the path the car drives in the next 2.5 s, so a frame can only be labelled where the expert drives
after it: the agent drives (its ticks flagged ``perturbed``, so packing drops the supervision their futures
shape) until the car is a little off its route, then the expert drives a few seconds from there and hands back.
The expert's stretches are the demonstrations: how the expert recovers from the learner's first small mistakes.
A takeover on a clock instead (§18) let wrong turns run on to other roads and cost route completion; two rounds
of this one gain DS (§19).
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Mapping
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from lad_drive.atomic import write_json_atomic
from lad_drive.errors import ConfigError
from lad_drive.seeding import stable_seed
from lad_drive.sim.types import RouteSpec

ROUTES_FILE = "on_policy_routes.json"  # in the round's root: every route driven, its agent share and takeovers


class DeviationTakeover:
    """The agent drives until the car is ``trigger_m`` off its route or ``trigger_deg`` off its heading; then the
    expert drives ``expert_s`` seconds (uniform in the range) from there, and hands back. The expert's stretches
    start from the learner's first small mistakes (near the route), not from wherever a clock left the car."""

    def __init__(self, cfg: Mapping, tick_s: float, seed: int):
        lo, hi = (float(v) for v in cfg["expert_s"])
        if not 0 < lo <= hi:
            raise ConfigError(f"on-policy expert_s must satisfy 0 < low <= high, got [{lo}, {hi}]")
        self.expert_s, self.tick_s = (lo, hi), tick_s
        self.trigger_m, self.trigger_rad = float(cfg["trigger_m"]), np.deg2rad(float(cfg["trigger_deg"]))
        self.window_m = float(cfg["search_window_m"])  # how far along the route the car's projection is searched
        self._start = round(float(cfg["start_after_s"]) / tick_s)  # the expert drives the route's first moments
        self._expert_until = self._start
        self._rng = np.random.default_rng(int(seed))
        self.takeovers = 0

    def agent_drives_now(self, world) -> bool:
        tick = world.tick
        if tick < self._expert_until:
            return False
        route = world.scene.route
        s, dist = route.project(np.asarray(world.ego.position), world.progress, self.window_m)
        error = (float(world.ego.heading) - float(route.heading[route.at(s)]) + np.pi) % (2 * np.pi) - np.pi
        if dist > self.trigger_m or abs(error) > self.trigger_rad:
            self._expert_until = tick + max(1, round(self._rng.uniform(*self.expert_s) / self.tick_s))
            self.takeovers += 1
            return False
        return True


def drive_on_policy(agent, world, spec: RouteSpec, root: Path, cfg, seed: int, index: int, schedule: Mapping) -> dict:
    """Drive one route under :class:`DeviationTakeover` and write its folder; return its side-file entries."""
    from lad_drive.sim.collect import record_route

    t0 = time.perf_counter()
    agent.reset(stable_seed("on_policy_noise", seed, spec.route_id))
    schedule_seed = stable_seed("on_policy", seed, spec.route_id)
    takeovers = DeviationTakeover(schedule, world.tick_s, schedule_seed)
    agent_ticks = 0

    def learner_or_expert(obs):
        nonlocal agent_ticks
        expert = world.expert_control()  # every tick: the expert's speed controller keeps its state
        learner = agent.step(obs, timestamp=obs.tick * world.tick_s)
        agent_drives = takeovers.agent_drives_now(world)
        agent_ticks += int(agent_drives)
        return (learner if agent_drives else expert), {"perturbed": bool(agent_drives)}

    entries, _ = record_route(world, spec, root, cfg, seed, index, learner_or_expert,
                              lambda recording, record: recording.num_frames >= int(cfg.recorder.min_route_frames))
    return {**entries, "schedule_seed": schedule_seed, "agent_share": agent_ticks / max(1, entries["num_frames"]),
            "takeovers": takeovers.takeovers, "seconds": time.perf_counter() - t0}


_WORKER: dict = {}


def _worker_init(checkpoint: str, sim_cfg: dict, agent_cfg: dict | None) -> None:
    import torch

    from lad_drive.agent.loading import build_agent
    from lad_drive.sim.world import EmbeddedWorld

    torch.set_num_threads(1)
    _WORKER.update(agent=build_agent(checkpoint, agent_cfg), world=EmbeddedWorld(OmegaConf.create(sim_cfg)),
                   cfg=OmegaConf.create(sim_cfg))


def _worker_drive(spec: dict, root: str, seed: int, index: int, schedule_cfg: dict) -> dict:
    return drive_on_policy(_WORKER["agent"], _WORKER["world"], RouteSpec.from_dict(spec), Path(root), _WORKER["cfg"],
                           seed, index, schedule_cfg)


def merge_side_files(root: Path, base: Path | None, results: list[dict]) -> None:
    """The root's side files: ``base``'s entries (its routes are hard-linked in) followed by the kept new routes'."""
    from lad_drive.sim.collect import write_side_files

    write_side_files(root, [r for r in results if r["keep"]], base)


def training_routes(sim_cfg, suite: str, seed: int, num_routes: int, val_weathers, val_towns) -> list[RouteSpec]:
    """The routes of ``suite`` (``seed``, ``num_routes``: the base data's) that packing puts in the training split
    (data_tools/clips.py: a route of a validation weather or town is validation): the ones a round drives again."""
    from lad_drive.sim.suites import load_suite

    weathers, towns = {int(w) for w in val_weathers or []}, {int(t) for t in val_towns or []}
    return [s for s in load_suite(suite, int(seed), sim_cfg, num_routes=int(num_routes))
            if s.weather_id not in weathers and s.town_id not in towns]


def describe_round(results: list[dict]) -> str:
    """One line on a round's drives (what the pipeline stage and the script print)."""
    kept = [r for r in results if r["keep"]]
    frames = sum(r["num_frames"] for r in kept)
    share = sum(r["agent_share"] * r["num_frames"] for r in kept) / max(1, frames)
    return (f"{len(kept)}/{len(results)} training-split routes kept, {frames} frames, agent share {share:.2f}, "
            f"{sum(r['takeovers'] for r in kept)} takeovers")


def collect_on_policy(checkpoint: str | Path, root: Path, specs: list[RouteSpec], sim_cfg, schedule_cfg: Mapping,
                      seed: int, index_offset: int, base: Path | None = None, agent_cfg=None, workers: int = 1,
                      progress: bool = True) -> list[dict]:
    """Drive ``specs`` with the agent of ``checkpoint`` under takeovers into ``root``. With ``base`` (a dataset root
    of the expert's drives), ``root`` first gets its routes as hard links: the aggregate DAgger trains on.
    Route folder names use ``index + index_offset`` so they never meet ``base``'s."""
    from tqdm import tqdm

    from lad_drive.sim.config import as_sim_config

    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
    sim_cfg = as_sim_config(sim_cfg)
    root = Path(root)
    if base is not None:
        shutil.copytree(base, root, copy_function=os.link, dirs_exist_ok=False)
    root.mkdir(parents=True, exist_ok=True)
    container = OmegaConf.to_container(sim_cfg, resolve=True)
    agent_container = None if agent_cfg is None else OmegaConf.to_container(OmegaConf.create(agent_cfg), resolve=True)
    jobs = [(s.to_dict(), str(root), int(seed), index_offset + i, dict(schedule_cfg)) for i, s in enumerate(specs)]
    bar = tqdm(total=len(jobs), desc="on-policy routes", unit="route", disable=not progress)
    results = []
    context = get_context(str(sim_cfg.recorder.multiprocessing_context))
    with ProcessPoolExecutor(max(1, int(workers)), mp_context=context, initializer=_worker_init,
                             initargs=(str(checkpoint), container, agent_container)) as pool:
        for future in [pool.submit(_worker_drive, *job) for job in jobs]:
            results.append(future.result())
            bar.update(1)
    bar.close()
    results.sort(key=lambda r: r["index"])
    merge_side_files(root, base, results)
    write_json_atomic(root / ROUTES_FILE, sort_keys=False, data=(
        {"checkpoint": str(checkpoint), "seed": int(seed), "schedule": dict(schedule_cfg),
         "routes": [{k: r[k] for k in ("name", "keep", "num_frames", "agent_share", "takeovers", "seconds", "spec")}
                    | {"status": r["record"]["status"]} for r in results]}))
    return results
