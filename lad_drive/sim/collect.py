"""Drive routes with the expert and write a dataset root in the LMDrive layout (``lad-data synth``).

Routes are independent, so they run in worker processes; the root side files (navigation list, notices,
dataset index) are written by the parent in route order, which keeps the output identical for any worker count.
"""

from __future__ import annotations

import json
import shutil
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from lad_drive.atomic import write_text_atomic
from lad_drive.sim.config import as_sim_config
from lad_drive.sim.recorder import RouteRecorder, route_folder_name
from lad_drive.sim.types import RouteSpec

NAVIGATION_LIST = "navigation_instruction_list.txt"
NOTICE_LIST = "notice_instruction_list.json"
DATASET_INDEX = "dataset_index.txt"
MANIFEST = "embedded_routes.json"
PREVIEW = "synth_preview.jpg"


@dataclass
class SynthSummary:
    root: Path
    kept: list[dict]
    dropped: list[dict]
    frames: int
    seconds: float

    @property
    def frames_per_second(self) -> float:
        return self.frames / max(self.seconds, 1e-9)


def _worker_init() -> None:
    """One OpenCV thread per worker process: the workers already fill the cores."""
    import cv2

    cv2.setNumThreads(1)


def record_route(world, spec: RouteSpec, root: Path, cfg, seed: int, index: int, drive, keep) -> tuple[dict, list]:
    """Reset ``world`` to ``spec`` and record every tick into the route's folder under ``root`` until the route
    ends — the loop the expert collection and the DAgger rounds share. ``drive(obs)`` gives the tick's control and
    extra measurement keys (the expert: none; on-policy: who drove); ``keep(recording, record)`` whether the folder
    stays. Returns the route's side-file entries and record, and the positions driven."""
    obs = world.reset(spec)
    name = route_folder_name(spec, world.scene.route.length, seed, index, cfg.recorder)
    recorder = RouteRecorder(Path(root), name, spec, int(cfg.sensors.cameras.jpeg_quality))
    max_ticks, driven = world.max_ticks(), [world.ego.position.copy()]
    while True:
        control, extra = drive(obs)
        recorder.add(obs, {**world.measurements(), **extra}, world.actors_data(), world.progress,
                     road_bev=world.road_bev())
        obs, done = world.step(control)
        driven.append(world.ego.position.copy())
        if done or world.tick >= max_ticks:
            break
    if not world.done:
        world.monitor.stop()
    recording = recorder.finish(world.stretches, int(cfg.recorder.min_route_frames),
                                int(cfg.expert.notice_min_gap_frames), next_odd=obs.lidar_odd)
    record = world.route_record()
    kept = bool(keep(recording, record))
    if not kept:
        shutil.rmtree(recorder.dir, ignore_errors=True)
    return {"name": name, "index": index, "keep": kept, "num_frames": recording.num_frames,
            "navigation": recording.navigation, "notices": recording.notices, "record": record,
            "spec": spec.to_dict()}, driven


def drive_and_record(spec_dict: dict, root: str, cfg_container: dict, seed: int, index: int) -> dict:
    """Worker: drive one route with the expert, write its folder, return its side-file entries and record."""
    from lad_drive.sim.world import EmbeddedWorld

    cfg = OmegaConf.create(cfg_container)
    spec, rec = RouteSpec.from_dict(spec_dict), cfg.recorder
    world = EmbeddedWorld(cfg)
    t0 = time.perf_counter()

    def keep(recording, record) -> bool:
        infractions = record["infractions"]
        collided = any(infractions[k] for k in ("collisions_pedestrian", "collisions_vehicle", "collisions_layout"))
        return (recording.num_frames >= int(rec.min_route_frames)
                and not (bool(rec.drop_failed_routes) and record["status"] != "Completed")
                and not (bool(rec.drop_collision_routes) and collided))

    entries, driven = record_route(world, spec, Path(root), cfg, seed, index,
                                   lambda obs: (world.expert_control(), {}), keep)
    overview = None
    if index < int(rec.preview_routes):
        from lad_drive.sim.bev import route_overview

        overview = route_overview(world, np.array(driven), int(cfg.sensors.cameras.height) * 4)
    return {**entries, "seconds": time.perf_counter() - t0, "overview": overview}


def write_side_files(root: Path, results: list[dict], base: Path | None = None) -> None:
    """navigation_instruction_list.txt (JSONL), notice_instruction_list.json, dataset_index.txt (LMDrive §4) of
    ``results``; with ``base`` (a root whose routes ``root`` holds too, e.g. as hard links), its entries first.
    Each file is written whole under a new inode (:func:`~lad_drive.atomic.write_text_atomic`), so ``base``'s own
    files stay as they are even where ``root``'s are hard links of them."""
    navigation = (base / NAVIGATION_LIST).read_text() if base else ""
    notices = json.loads((base / NOTICE_LIST).read_text()) if base else {}
    index = (base / DATASET_INDEX).read_text() if base else ""
    navigation += "".join(json.dumps(entry) + "\n" for r in results for entry in r["navigation"])
    notices.update({r["name"]: r["notices"] for r in results if r["notices"]})
    write_text_atomic(root / NAVIGATION_LIST, navigation)
    write_text_atomic(root / NOTICE_LIST, json.dumps(notices))
    write_text_atomic(root / DATASET_INDEX, index + "".join(f"{r['name']} {r['num_frames']}\n" for r in results))


def write_preview(root: Path, results: list[dict], count: int) -> Path | None:
    """A contact sheet of the first ``count`` routes: the route from above (route yellow, drive magenta) above
    the middle frame's rgb_full (front, left, right, rear), with the route name and the expert's status."""
    import cv2

    tiles = []
    for r in results[:count]:
        image = cv2.imread(str(root / r["name"] / "rgb_full" / f"{r['num_frames'] // 2:04d}.jpg")) if r["keep"] else None
        if image is None:
            continue
        top = r.get("overview")
        if top is not None:
            top = top[..., ::-1]
            scale = image.shape[1] / top.shape[1]
            top = cv2.resize(top, (image.shape[1], max(1, int(top.shape[0] * scale))))
            image = np.concatenate([top, image], axis=0)
        label = f"{r['name'][7:]} {r['record']['status'][:9]}"
        cv2.putText(image, label, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.3, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(image)
    if not tiles:
        return None
    height = max(t.shape[0] for t in tiles)
    tiles = [np.pad(t, ((0, height - t.shape[0]), (0, 2), (0, 0))) for t in tiles]
    path = root / PREVIEW
    cv2.imwrite(str(path), np.concatenate(tiles, axis=1))
    return path


def synthesize(root: Path, specs: list[RouteSpec], cfg=None, seed: int = 0, workers: int = 1,
               progress: bool = True) -> SynthSummary:
    """Drive ``specs`` and write the dataset root ``root`` (created; must not already hold a dataset)."""
    from tqdm import tqdm

    cfg = as_sim_config(cfg)
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    container = OmegaConf.to_container(cfg, resolve=True)
    t0 = time.perf_counter()
    jobs = [(s.to_dict(), str(root), container, int(seed), i) for i, s in enumerate(specs)]
    results: list[dict] = []
    bar = tqdm(total=len(jobs), desc="synth routes", unit="route", disable=not progress)
    if workers <= 1:
        for job in jobs:
            results.append(drive_and_record(*job))
            bar.update(1)
    else:
        context = get_context(str(cfg.recorder.multiprocessing_context))
        with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_worker_init) as pool:
            futures = [pool.submit(drive_and_record, *job) for job in jobs]
            for fut in futures:
                results.append(fut.result())
                bar.update(1)
    bar.close()
    results.sort(key=lambda r: r["index"])
    kept = [r for r in results if r["keep"]]
    write_side_files(root, kept)
    manifest = {
        "generator": "lad_drive.sim (embedded highway-env world)",
        "seed": int(seed),
        "routes": [{"name": r["name"], "kept": r["keep"], "num_frames": r["num_frames"], "spec": r["spec"],
                    "expert_record": r["record"], "seconds": round(r["seconds"], 3)} for r in results],
        "config": container,
    }
    (root / MANIFEST).write_text(json.dumps(manifest, indent=1))
    if int(cfg.recorder.preview_routes) > 0:
        write_preview(root, results, int(cfg.recorder.preview_routes))
    frames = sum(r["num_frames"] for r in results)
    return SynthSummary(root, kept, [r for r in results if not r["keep"]], frames, time.perf_counter() - t0)


def synthesize_suite(root: Path, cfg, suite: str = "train", seed: int = 0, num_routes: int | None = None,
                     workers: int = 1, progress: bool = True) -> SynthSummary:
    """:func:`synthesize` the routes of ``suite`` (``num_routes`` of them, or the suite's own count): what
    `lad-data synth` and the pipeline's data stage run. A ConfigError when no route was kept."""
    from lad_drive.errors import ConfigError
    from lad_drive.sim.suites import load_suite

    cfg = as_sim_config(cfg)
    summary = synthesize(root, load_suite(suite, seed, cfg, num_routes=num_routes), cfg, seed=seed, workers=workers,
                         progress=progress)
    if not summary.kept:
        raise ConfigError("no route was kept (all failed or were shorter than sim.recorder.min_route_frames)")
    return summary
