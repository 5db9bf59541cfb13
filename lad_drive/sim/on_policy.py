"""On-policy demonstrations (DAgger-style): the trained agent drives, the expert takes over and shows the way back.

A model trained on the expert's clean drives predicts well on the expert's states (docs/results.md §4: the model
predicts, the expert drives: DS 100) and badly on its own (it turns early and too shallow inside junctions, §17).
DAgger (Ross et al., 2011) trains on the states the learner reaches, labelled by the expert. Here the label of a
frame is the path the car drives in the next 2.5 s, so a frame can only be labelled where the expert drives
after it: each route alternates *agent stretches* (the agent's control drives; flagged ``perturbed`` so packing
drops the supervision their futures shape, as for recovery pulses) and *expert stretches* that start from
wherever the agent left the car. The expert stretches are the demonstrations: how the expert goes on from the
learner's mistakes. Times are in world ticks; the schedule is seeded per route.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Mapping
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from lad_drive.errors import ConfigError
from lad_drive.seeding import stable_seed
from lad_drive.sim.types import RouteSpec


class TakeoverSchedule:
    """Which ticks the agent drives: stretches of ``agent_s`` seconds, each followed by ``expert_s`` seconds of
    the expert (both uniform in their ranges), the first agent stretch ``start_after_s`` into the route."""

    def __init__(self, cfg: Mapping, tick_s: float, seed: int):
        agent_s, expert_s = (tuple(float(v) for v in cfg[key]) for key in ("agent_s", "expert_s"))
        for key, (lo, hi) in (("agent_s", agent_s), ("expert_s", expert_s)):
            if not 0 < lo <= hi:
                raise ConfigError(f"on-policy schedule {key} must satisfy 0 < low <= high, got [{lo}, {hi}]")
        rng = np.random.default_rng(int(seed))
        self._stretches: list[tuple[int, int]] = []  # (first tick, last tick + 1) of each agent stretch
        t, horizon = float(cfg.get("start_after_s", 0.0)), float(cfg.get("max_route_s", 3600.0))
        while t < horizon:
            length = rng.uniform(*agent_s)
            self._stretches.append((round(t / tick_s), round((t + length) / tick_s)))
            t += length + rng.uniform(*expert_s)

    def agent_drives(self, tick: int) -> bool:
        for start, end in self._stretches:
            if start <= tick < end:
                return True
            if tick < start:
                return False
        return False


def drive_on_policy(agent, world, spec: RouteSpec, root: Path, cfg, seed: int, index: int, schedule: Mapping) -> dict:
    """Drive one route under ``TakeoverSchedule`` and write its folder; return its side-file entries."""
    from lad_drive.sim.recorder import RouteRecorder, route_folder_name

    t0 = time.perf_counter()
    agent.reset(stable_seed("on_policy_noise", seed, spec.route_id))
    obs = world.reset(spec)
    name = route_folder_name(spec, world.scene.route.length, seed, index, cfg.recorder)
    recorder = RouteRecorder(Path(root), name, spec, int(cfg.sensors.cameras.jpeg_quality))
    schedule_seed = stable_seed("on_policy", seed, spec.route_id)
    takeovers = TakeoverSchedule(schedule, world.tick_s, schedule_seed)
    agent_ticks = 0
    while True:
        expert = world.expert_control()  # every tick: the expert's speed controller keeps its state
        learner = agent.step(obs, timestamp=obs.tick * world.tick_s)
        agent_drives = takeovers.agent_drives(world.tick)
        agent_ticks += int(agent_drives)
        measurements = world.measurements()
        measurements["perturbed"] = bool(agent_drives)
        recorder.add(obs, measurements, world.actors_data(), world.progress, road_bev=world.road_bev())
        obs, done = world.step(learner if agent_drives else expert)
        if done or world.tick >= world.max_ticks():
            break
    if not world.done:
        world.monitor.stop()
    recording = recorder.finish(world.stretches, int(cfg.recorder.min_route_frames),
                                int(cfg.expert.notice_min_gap_frames), next_odd=obs.lidar_odd)
    keep = recording.num_frames >= int(cfg.recorder.min_route_frames)
    if not keep:
        shutil.rmtree(recorder.dir, ignore_errors=True)
    record = world.route_record()
    return {"name": name, "index": index, "keep": keep, "num_frames": recording.num_frames,
            "navigation": recording.navigation, "notices": recording.notices, "record": record,
            "spec": spec.to_dict(), "schedule_seed": schedule_seed, "agent_share": agent_ticks / max(1, recording.num_frames),
            "seconds": time.perf_counter() - t0}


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
    """The root's side files: ``base``'s entries (its routes are hard-linked in) followed by the new routes'."""
    from lad_drive.sim.collect import DATASET_INDEX, NAVIGATION_LIST, NOTICE_LIST

    kept = [r for r in results if r["keep"]]
    navigation = (base / NAVIGATION_LIST).read_text() if base else ""
    notices = json.loads((base / NOTICE_LIST).read_text()) if base else {}
    index = (base / DATASET_INDEX).read_text() if base else ""
    with open(root / NAVIGATION_LIST, "w") as f:
        f.write(navigation)
        for r in kept:
            for entry in r["navigation"]:
                f.write(json.dumps(entry) + "\n")
    notices.update({r["name"]: r["notices"] for r in kept if r["notices"]})
    (root / NOTICE_LIST).write_text(json.dumps(notices))
    (root / DATASET_INDEX).write_text(index + "".join(f"{r['name']} {r['num_frames']}\n" for r in kept))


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
    (root / "on_policy_routes.json").write_text(json.dumps(
        {"checkpoint": str(checkpoint), "seed": int(seed), "schedule": dict(schedule_cfg),
         "routes": [{k: r[k] for k in ("name", "keep", "num_frames", "agent_share", "seconds", "spec")}
                    | {"status": r["record"]["status"]} for r in results]}, indent=1))
    return results
