"""Drive a route suite of the embedded world with a LAD-Drive agent and write a leaderboard-1.0 results file.

``run_suite`` is both the ``lad-eval closed-loop`` backend and the closed-loop stage of ``make train``. Every
route gets its own diffusion-noise seed derived from the run seed and the route id (logged in the record's
``meta.noise_seed``), so a run is reproducible and routes do not share noise. The results file is rewritten
after each route, as the leaderboard does, so an interrupted run leaves a valid (partial) file behind.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf
from tqdm.auto import tqdm

from lad_drive.agent.config import as_agent_config
from lad_drive.agent.loading import build_agent
from lad_drive.errors import ConfigError
from lad_drive.eval.leaderboard import (
    STATUS_COMPLETED,
    STATUS_FAILED,
    InfractionEvent,
    RouteOutcome,
    results_document,
    route_record,
    write_results,
)
from lad_drive.parts import check_part, in_part
from lad_drive.seeding import stable_seed

# What the embedded world's rig reports as sensors (the results file's ``sensors`` list).
EMBEDDED_SENSORS = ("embedded.camera.front", "embedded.camera.left", "embedded.camera.right", "embedded.camera.rear",
                    "embedded.lidar", "embedded.gnss", "embedded.imu", "embedded.speedometer")


def route_noise_seed(seed: int, route_id: str) -> int:
    """The per-route diffusion seed: stable across processes (``hash`` of a str is salted)."""
    return stable_seed(int(seed), route_id)


def outcome_from_world_record(raw: dict, index: int, duration_system: float, extra_meta: dict | None = None
                              ) -> RouteOutcome:
    """The embedded world's raw ``route_record()`` → a scorable :class:`RouteOutcome`.

    The world lists events (key + leaderboard message) and the outside-lanes share separately; a route that is
    still "Running" (stopped by a tick cap) is a plain failure, as leaderboard 1.0 scores an interrupted route.
    """
    events = [InfractionEvent(e["key"], e["message"]) for e in raw.get("events", []) if e["key"] != "outside_route_lanes"]
    pct = float(raw.get("outside_route_lanes_pct", 0.0) or 0.0)
    if pct > 0:
        messages = raw.get("infractions", {}).get("outside_route_lanes") or [f"Agent went outside its route lanes ({pct:.2f}%)"]
        events.append(InfractionEvent("outside_route_lanes", messages[-1], percentage=pct))
    status = str(raw.get("status", ""))
    completed = status == STATUS_COMPLETED
    prefix = STATUS_FAILED + " - "
    failure = status[len(prefix):] if status.startswith(prefix) else ""
    meta = {key: raw[key] for key in ("driven_distance", "ticks", "tick_s", "town_id", "weather_id", "family",
                                      "misleading", "notices") if key in raw}  # the last two: benchmark tracks only
    meta.update(extra_meta or {})
    return RouteOutcome(
        route_id=str(raw["route_id"]),
        index=int(index),
        route_length=float(raw["route_length"]),
        route_completion=float(raw.get("route_completion", 0.0)),
        completed=completed,
        events=events,
        failure=failure,
        duration_game=float(raw.get("duration_game", 0.0)),
        duration_system=float(duration_system),
        extra_meta=meta,
    )


def sim_config(cfg: Any):
    """The embedded world's config a closed-loop run uses: the run config's ``sim`` node if it has one, else
    conf/sim's defaults."""
    from lad_drive.sim.config import as_sim_config, load_sim_config

    if cfg is not None:
        node = cfg if OmegaConf.is_config(cfg) else OmegaConf.create(cfg)
        if "sim" in node:
            return as_sim_config(node)
    return load_sim_config()


def suite_routes(suite: str, seed: int, sim_cfg, max_routes: int | None = None) -> list:
    """The routes a closed-loop run drives: ``suite`` for ``seed``, the first ``max_routes`` of them if given."""
    from lad_drive.sim import load_suite

    routes = list(load_suite(suite, seed, cfg=sim_cfg))
    if max_routes is not None:
        routes = routes[: int(max_routes)]
    if not routes:
        raise ConfigError(f"suite {suite!r} has no routes")
    return routes


def default_results_path(suite: str, seed: int, out_dir: str | Path | None = None) -> Path:
    """``<out_dir>/<suite>_seed<S>.json`` (default ``$LAD_OUTPUT_DIR/closed_loop``): the suite name in the file name
    lets ``lad-eval summarize`` group it by track."""
    import os

    folder = Path(out_dir) if out_dir is not None else Path(os.environ.get("LAD_OUTPUT_DIR", "outputs")) / "closed_loop"
    return folder / f"{suite}_seed{int(seed)}.json"


def _drive_route(agent, world, route, index: int, seed: int, loop_cfg, suite: str, out_path: Path,
                 gif: bool) -> dict:
    """Drive one route with ``agent`` (reset to the route's noise seed) and return its leaderboard record."""
    noise_seed = route_noise_seed(seed, route.route_id)
    agent.reset(noise_seed)
    obs = world.reset(route)
    cap = int(loop_cfg.max_ticks) if loop_cfg.max_ticks is not None else world.max_ticks()
    bev = None
    if gif:
        from lad_drive.agent.bev import BevRenderer

        bev = BevRenderer(loop_cfg.bev_range_m)
    frames = []
    started = time.perf_counter()
    done, ticks, braked, avoided = False, 0, 0, 0
    while not done and ticks < cap:
        control = agent.step(obs, timestamp=obs.tick * world.tick_s)
        braked += int(bool(getattr(agent.last, "safety_brake", False)))
        avoided += int(bool(getattr(agent.last, "kerb_avoided", False)))
        if bev is not None and ticks % int(loop_cfg.bev_every) == 0 and agent.last is not None:
            frames.append(bev.draw(agent.last, title=f"{suite} {route.route_id}"))
        obs, done = world.step(control)
        ticks += 1
    elapsed = time.perf_counter() - started
    extra = {"noise_seed": noise_seed}
    if getattr(getattr(agent, "safety_brake", None), "enabled", False):
        extra["safety_brake_ticks"] = braked  # ticks the LiDAR guard braked (agent.safety_brake)
    if getattr(getattr(agent, "kerb_avoidance", None), "enabled", False):
        extra["kerb_avoided_ticks"] = avoided  # ticks a kerb-clear mode replaced the choice (agent.kerb_avoidance)
    outcome = outcome_from_world_record(world.route_record(), index, elapsed, extra)
    if frames:
        from lad_drive.agent.bev import save_gif

        fps = float(loop_cfg.gif_speedup) / (world.tick_s * int(loop_cfg.bev_every))
        save_gif(frames, out_path.parent / f"{out_path.stem}_bev" / f"{route.route_id}.gif", fps)
    return route_record(outcome)


_WORKER: dict = {}


def _worker_init(checkpoint: str, agent_cfg: dict, sim_cfg: dict, run_cfg: Any) -> None:
    """One agent and one world per worker process, built once (one intra-op thread: the workers fill the cores).

    A failure is kept and raised by the worker's first route, so the parent re-raises its error (a bad checkpoint
    or agent config reads as with one worker) instead of a pool broken by a failed initializer."""
    from lad_drive.sim import EmbeddedWorld

    torch.set_num_threads(1)
    try:
        agent_cfg = OmegaConf.create(agent_cfg)
        _WORKER.update(agent=build_agent(checkpoint, agent_cfg, run_cfg),
                       world=EmbeddedWorld(OmegaConf.create(sim_cfg)), loop_cfg=agent_cfg.closed_loop)
    except Exception as exc:  # handed to the parent through the first future
        _WORKER["error"] = exc


def _worker_drive(route_dict: dict, index: int, seed: int, suite: str, out_path: str, gif: bool) -> dict:
    from lad_drive.sim.types import RouteSpec

    if "error" in _WORKER:
        raise _WORKER["error"]
    return _drive_route(_WORKER["agent"], _WORKER["world"], RouteSpec.from_dict(route_dict), index, seed,
                        _WORKER["loop_cfg"], suite, Path(out_path), gif)


def run_suite(
    checkpoint_path_or_model: str | Path | torch.nn.Module,
    suite: str = "tiny",
    seed: int = 0,
    out_path: str | Path | None = None,
    cfg: Any = None,
    gif: bool = False,
    run_cfg: Any = None,
    max_routes: int | None = None,
    progress: bool = True,
    out_dir: str | Path | None = None,
    workers: int = 1,
    part: tuple[int, int] | None = None,
) -> dict:
    """Drive every route of ``suite`` and return (and write) the leaderboard-1.0 results document.

    ``cfg`` may hold ``agent`` and ``sim`` sections (a full run config) or be None (conf/agent + conf/sim
    defaults). ``run_cfg`` is the training config of an in-memory model (a checkpoint carries its own).
    The file goes to ``out_path``, else ``out_dir/<suite>_seed<S>.json`` (``out_dir`` defaults to
    ``$LAD_OUTPUT_DIR/closed_loop``); ``max_routes`` drives only the first routes of the suite. ``workers`` > 1
    drives routes in that many processes (one agent and world each, one thread each); every route's noise seed
    depends on the route only, so the results are the same for any worker count. ``part=(i, n)`` drives only the
    suite's routes ``k`` with ``k % n == i`` (one task of a SLURM array); ``lad-eval merge-parts`` joins the n
    part files into the file one run would write (lad_drive/eval/merge_parts.py).
    """
    part = check_part(part) if part is not None else None
    agent_cfg = as_agent_config(cfg)
    sim_cfg = sim_config(cfg)
    suite_list = suite_routes(suite, seed, sim_cfg, max_routes)
    indices = [k for k in range(len(suite_list)) if in_part(k, part)]
    if not indices:
        raise ConfigError(f"part {part[0]}/{part[1]} of suite {suite!r} ({len(suite_list)} routes) has no route")
    routes = [suite_list[k] for k in indices]
    out_path = Path(out_path) if out_path is not None else default_results_path(suite, seed, out_dir)
    in_memory = isinstance(checkpoint_path_or_model, torch.nn.Module)
    extra = {
        "world": "embedded",
        "suite": suite,
        "seed": int(seed),
        "checkpoint": "<in-memory model>" if in_memory else str(checkpoint_path_or_model),
        "noise_seeds": {route.route_id: route_noise_seed(seed, route.route_id) for route in routes},
    }
    if part is not None:
        extra.update(part=list(part), route_indices=indices, suite_routes=len(suite_list))
    workers = max(1, min(int(workers), len(routes)))
    if workers > 1 and in_memory:
        raise ConfigError("closed loop with --workers > 1 needs a checkpoint file, not an in-memory model")
    records: list[dict | None] = [None] * len(routes)
    agent = build_agent(checkpoint_path_or_model, agent_cfg, run_cfg) if workers == 1 else None  # fails early
    bar = tqdm(total=len(routes), desc=f"closed loop {suite}", unit="route", disable=not progress)

    def finished(index: int, record: dict) -> None:
        records[index] = record
        done = [r for r in records if r is not None]
        write_results(out_path, results_document(done, len(routes), list(EMBEDDED_SENSORS), extra))
        bar.update(1)
        bar.set_postfix(DS=f"{record['scores']['score_composed']:.1f}", RC=f"{record['scores']['score_route']:.0f}",
                        status=record["status"][:24])

    if workers == 1:
        from lad_drive.sim import EmbeddedWorld

        world = EmbeddedWorld(sim_cfg)
        for slot, (index, route) in enumerate(zip(indices, routes)):
            finished(slot, _drive_route(agent, world, route, index, seed, agent_cfg.closed_loop, suite, out_path,
                                        gif))
    else:
        from concurrent.futures import ProcessPoolExecutor, as_completed
        from multiprocessing import get_context

        init = (str(checkpoint_path_or_model), OmegaConf.to_container(agent_cfg, resolve=True),
                OmegaConf.to_container(sim_cfg, resolve=True),
                None if run_cfg is None else OmegaConf.to_container(OmegaConf.create(run_cfg), resolve=True))
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=_worker_init,
                                 initargs=init) as pool:
            futures = {pool.submit(_worker_drive, route.to_dict(), index, int(seed), suite, str(out_path), gif): slot
                       for slot, (index, route) in enumerate(zip(indices, routes))}
            for future in as_completed(futures):
                finished(futures[future], future.result())
    document = results_document(list(records), len(routes), list(EMBEDDED_SENSORS), extra)
    write_results(out_path, document)
    bar.close()
    return document
