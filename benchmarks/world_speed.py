"""Embedded-world speed: physics steps/s, closed-loop steps/s with sensors, and recorded frames/s (lad-data synth).

Run from the repo root: ``.venv/bin/python benchmarks/world_speed.py [--seconds 20] [--routes 8]``.
All settings run in one process on the same machine and load, side by side:

* ``physics``: highway-env kinematics + IDM traffic + infraction checks, expert driving (``world.advance``)
* ``closed loop``: the same plus the four cameras and both LiDAR half sweeps (``world.step``)
* ``synth 1w`` / ``synth 2w``: expert drives written in the LMDrive layout with 1 and 2 worker processes

The last line is the recorder with 2 workers, the setting ``make train`` uses:
``world_speed: FPS frames/s (target 100 frames/s)``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")

from lad_drive.sim import EmbeddedWorld, load_sim_config, load_suite  # noqa: E402
from lad_drive.sim.collect import synthesize  # noqa: E402

TARGET_FPS = 100.0


def time_world(cfg, routes, seconds: float, sensors: bool) -> tuple[float, int]:
    """Ticks per second of the expert driving ``routes`` (cycled) for ``seconds``."""
    world = EmbeddedWorld(cfg)
    ticks, busy, i = 0, 0.0, 0
    while busy < seconds:
        world.reset(routes[i % len(routes)])
        i += 1
        t0 = time.perf_counter()
        for _ in range(world.max_ticks()):
            control = world.expert_control()
            done = world.step(control)[1] if sensors else world.advance(control)
            ticks += 1
            if done or time.perf_counter() - t0 + busy > seconds:
                break
        busy += time.perf_counter() - t0
    return ticks / busy, ticks


def time_synth(cfg, routes, workers: int, seed: int) -> tuple[float, int, float]:
    with tempfile.TemporaryDirectory() as tmp:
        summary = synthesize(Path(tmp) / "routes", routes, cfg, seed=seed, workers=workers, progress=False)
    return summary.frames_per_second, summary.frames, summary.seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="timing per world setting")
    parser.add_argument("--routes", type=int, default=8, help="routes per synth setting")
    parser.add_argument("--suite", default="tiny")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="conf/sim override, e.g. --set sensors.cameras.width=800")
    args = parser.parse_args()

    cfg = load_sim_config(args.overrides)
    routes = load_suite(args.suite, args.seed, cfg, num_routes=args.routes)
    cam = cfg.sensors.cameras
    print(f"suite {args.suite}, {len(routes)} routes, cameras 4 x {cam.width}x{cam.height}, "
          f"lidar {cfg.sensors.lidar.channels} channels, tick {cfg.world.physics_dt_s * cfg.world.substeps_per_tick} s, "
          f"{os.cpu_count()} CPUs")
    rows = []
    rate, n = time_world(cfg, routes, args.seconds, sensors=False)
    rows.append(("physics (advance)", f"{rate:8.0f} steps/s", f"{n} ticks"))
    rate, n = time_world(cfg, routes, args.seconds, sensors=True)
    rows.append(("closed loop + sensors (step)", f"{rate:8.0f} steps/s", f"{n} ticks"))
    fps = {}
    for workers in (1, 2):
        fps[workers], frames, secs = time_synth(cfg, routes, workers, args.seed)
        rows.append((f"synth, {workers} worker(s)", f"{fps[workers]:8.0f} frames/s", f"{frames} frames in {secs:.1f} s"))
    width = max(len(r[0]) for r in rows)
    print(f"{'setting':<{width}}  {'rate':>17}  detail")
    for name, rate_s, detail in rows:
        print(f"{name:<{width}}  {rate_s:>17}  {detail}")
    print(f"world_speed: {fps[2]:.0f} frames/s (target {TARGET_FPS:.0f} frames/s)")


if __name__ == "__main__":
    main()
