"""Agent tick rate at the tiny config: preprocess + encode newest frame + model.predict on the window + PID.

Run from the repo root: ``.venv/bin/python benchmarks/agent_tick.py [--ckpt CKPT] [--seconds 120]``.
Without a checkpoint a random-initialised model of the embedded default (``experiment=tiny``: the tiny model with
its heading and drivable-area heads, the filter armed) is built; weights do not change the cost. The window is
filled to its steady state (40 frames) before timing, with observations of the embedded world's raw size. Settings
are timed side by side in one run (same machine, same load): fp32 with and without packed head weights
(``agent.inference.pack_weights``), each without and with the per-frame Q-Former cache
(``agent.inference.cache_frame_queries``: before / after issue 13), and bf16 autocast with the cache. The last line
reports the fastest setting: ``agent_tick: HZ Hz (target >= 20 Hz)``.
"""

from __future__ import annotations

import argparse
import copy
import os
import statistics
import time

import numpy as np
import torch
from omegaconf import OmegaConf

from lad_drive.agent.config import load_agent_config
from lad_drive.agent.loading import build_agent
from lad_drive.config import CONF_DIR
from lad_drive.constants import MAX_CLIP_FRAMES
from lad_drive.sim.types import Observation

TARGET_HZ = 20.0


def _observations(count: int, height: int, width: int, lidar_points: int, seed: int = 0) -> list[Observation]:
    rng = np.random.default_rng(seed)
    out = []
    for tick in range(count):
        cameras = {v: rng.integers(0, 255, (height, width, 3), dtype=np.uint8) for v in ("front", "left", "right", "rear")}
        half = rng.normal(0.0, 15.0, (lidar_points // 2, 4)).astype(np.float32)
        out.append(Observation(cameras=cameras, lidar=half, lidar_odd=half[::-1].copy(), speed=4.0,
                               compass=0.01 * tick, gps=(0.4 * tick, 0.0), target_point=(60.0, 5.0),
                               instruction_id=4, instruction_args=[],
                               instruction_text="turn left at the next intersection", tick=tick))
    return out


SETTINGS = {  # name -> (bf16 autocast, pack_weights, cache_frame_queries)
    "fp32": (False, False, False),
    "fp32 packed": (False, True, False),
    "fp32 +qcache": (False, False, True),
    "fp32 packed +qcache": (False, True, True),
    "bf16 +qcache": (True, True, True),
}


def _agent(model, bf16: bool, pack: bool, cache: bool, run_cfg: dict | None, cameras):
    cfg = load_agent_config()
    cfg.inference.autocast_bf16 = bf16
    cfg.inference.pack_weights = pack
    cfg.inference.cache_frame_queries = cache
    if not isinstance(model, str):
        model = copy.deepcopy(model)  # the agent prepares its model's heads in place
    cfg.controller.initial_brake_ticks = 0
    if cameras is not None:
        cfg.preprocess.cameras = cameras
    return build_agent(model, cfg, run_cfg)


def _fill_window(agent, observations: list[Observation], warmup: int) -> None:
    """Bring the buffer to its steady state (full window) quickly: a few real ticks, then copies of the last
    entry's cached tokens (vision tokens and, when the agent caches them, Q-Former tokens)."""
    from lad_drive.agent.frame_buffer import BufferEntry

    for tick, obs in enumerate(observations[:4]):
        obs.tick = tick  # a previous timing loop may have renumbered these observations
        agent.step(obs)
    template = agent.buffer.entries[-1]
    for tick in range(4, warmup):
        observations[tick].tick = tick
        agent.buffer.push(BufferEntry(template.vision_tokens, template.speed, template.yaw, template.target_point,
                                      tick * agent.tick_s, frame_queries=template.frame_queries))


def _time_ticks(agent, observations: list[Observation], warmup: int, seconds: float):
    """Per-tick wall and process-CPU times (s) with a full window, plus the mean split preprocess / encode
    (with the newest frame's Q-Former when cached) / predict+PID (ms)."""
    _fill_window(agent, observations, warmup)
    ticks, cpu, split = [], [], {"preprocess": 0.0, "encode": 0.0, "predict+pid": 0.0}
    deadline = time.perf_counter() + seconds
    i = warmup
    while time.perf_counter() < deadline or len(ticks) < 5:
        obs = observations[i % len(observations)]
        obs.tick = i  # monotonic time for the frame buffer
        a = time.perf_counter()
        frame = agent.preprocessor.frame(obs)
        b = time.perf_counter()
        agent.encode(frame, obs.instruction_text)
        c, cpu_start = time.perf_counter(), time.process_time()
        agent.step(obs)  # the real tick (includes its own preprocess + encode)
        d = time.perf_counter()
        cpu.append(time.process_time() - cpu_start)
        ticks.append(d - c)
        split["preprocess"] += b - a
        split["encode"] += c - b
        split["predict+pid"] += (d - c) - (b - a) - (c - b)
        i += 1
    n = len(ticks)
    return ticks, cpu, {k: 1000.0 * v / n for k, v in split.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ckpt", default=None, help="Lightning checkpoint (default: random-init tiny model)")
    parser.add_argument("--seconds", type=float, default=22.0, help="timed seconds per setting")
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads (the target is for 2 cores)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    sensors = OmegaConf.load(CONF_DIR / "sim" / "sensors.yaml")
    height, width = int(sensors.cameras.height), int(sensors.cameras.width)
    lidar_points = 2 * int(180 / float(sensors.lidar.azimuth_resolution_deg)) * int(sensors.lidar.channels)
    if args.ckpt:
        model, run_cfg, cameras = args.ckpt, None, None
    else:
        from lad_drive.config import compose
        from lad_drive.models import build_model

        composed = compose(["experiment=tiny"])  # what `make train` trains and its closed loop drives
        model = build_model(composed.model)
        if model.drivable_head is not None:  # an untrained head vetoes nothing; time the filter a trained one runs
            model.drivable_head.cells_seen.fill_(1.0)
        features = OmegaConf.to_container(composed.data.features, resolve=True)
        features.update({"max_frames": int(composed.data.max_frames), "seed": 0})
        run_cfg = {"model": {"name": "lad_drive_tiny"}, "data": {"features": features}}
        cameras = OmegaConf.to_container(OmegaConf.merge(OmegaConf.load(CONF_DIR / "pack" / "default.yaml").cameras,
                                                         OmegaConf.load(CONF_DIR / "pack" / "embedded.yaml").cameras))
    agent_cfg = load_agent_config()
    # A full window (null = the checkpoint's, at most 40 frames) needs frames * frame_interval / tick s of warm-up.
    window = agent_cfg.buffer.max_frames or MAX_CLIP_FRAMES
    warmup = int(np.ceil(window * agent_cfg.buffer.frame_interval_s / agent_cfg.inference.tick_s))
    observations = _observations(warmup + 64, height, width, lidar_points)

    rows = []
    for name, (bf16, pack, cache) in SETTINGS.items():
        agent = _agent(model, bf16, pack, cache, run_cfg, cameras)
        ticks, cpu, split = _time_ticks(agent, observations, warmup, args.seconds)
        median = statistics.median(ticks)
        rows.append((name, len(agent.buffer), len(ticks), 1000 * median,
                     1000 * float(np.percentile(ticks, 90)), 1000 * statistics.median(cpu), 1.0 / median, split))

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"agent tick, tiny config, {args.threads} threads, views {width}x{height}, ~{lidar_points} LiDAR points, "
          f"1-min load average {load:.1f} on {os.cpu_count()} cores (wall times grow with other processes' load)")
    print(f"{'setting':<20} {'window':>6} {'ticks':>6} {'median ms':>10} {'p90 ms':>8} {'CPU ms':>7} {'Hz':>7}"
          "   split (ms)")
    for name, window, n, med, p90, cpu_ms, hz, split in rows:
        parts = ", ".join(f"{k} {v:.1f}" for k, v in split.items())
        print(f"{name:<20} {window:>6} {n:>6} {med:>10.1f} {p90:>8.1f} {cpu_ms:>7.1f} {hz:>7.1f}   {parts}")
    hz = {row[0]: row[6] for row in rows}
    print(f"Q-Former cache, fp32 packed (the agent's default): {hz['fp32 packed']:.1f} -> "
          f"{hz['fp32 packed +qcache']:.1f} Hz ({hz['fp32 packed +qcache'] / hz['fp32 packed']:.2f}x)")
    best = max(rows, key=lambda r: r[6])
    print(f"agent_tick: {best[6]:.1f} Hz (target >= {TARGET_HZ:.0f} Hz)")


if __name__ == "__main__":
    main()
