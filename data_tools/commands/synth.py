"""`lad-data synth OUT --routes N --seed S [--suite tiny|short|long|crossroads] [--workers N]`.

Drives seeded routes of the embedded highway-env world with the privileged expert and writes them to OUT in the
LMDrive layout (route folders + navigation_instruction_list.txt, notice_instruction_list.json, dataset_index.txt),
so `lad-data pack` reads them exactly like real LMDrive data.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from lad_drive.errors import CommandError

SIDE_FILES = ("navigation_instruction_list.txt", "dataset_index.txt", "notice_instruction_list.json")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", type=Path, help="dataset root to create (route folders + LMDrive side files)")
    parser.add_argument("--routes", type=int, default=None,
                        help="number of routes (default: the suite's sim.suites.<suite>.num_routes)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the routes, traffic and sensor noise")
    parser.add_argument("--suite", default="train",
                        help="train (default: training routes, never an evaluation route), tiny | short | long "
                             "(LangAuto-like tracks) or crossroads")
    parser.add_argument("--workers", type=int, default=1, help="worker processes (routes run in parallel)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a conf/sim value, e.g. --set sensors.cameras.width=320 (repeatable)")
    parser.add_argument("--force", action="store_true",
                        help="write into OUT even if it already holds a dataset (the side files and route folders "
                             "of the same name are replaced; other folders are left alone and not indexed)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
    from lad_drive.errors import ConfigError
    from lad_drive.sim.collect import synthesize_suite
    from lad_drive.sim.config import load_sim_config

    if args.routes is not None and args.routes < 1:
        raise CommandError(f"--routes must be >= 1, got {args.routes}")
    if args.workers < 1:
        raise CommandError(f"--workers must be >= 1, got {args.workers}")
    out: Path = args.out
    if out.exists() and not out.is_dir():
        raise CommandError(f"{out} exists and is not a folder")
    if out.is_dir() and not args.force and any((out / f).exists() for f in SIDE_FILES):
        raise CommandError(f"{out} already holds a dataset (side files present); choose another folder or --force")
    bad = [o for o in args.overrides if "=" not in o]
    if bad:
        raise CommandError(f"--set expects KEY=VALUE, got {bad[0]!r}")
    try:
        summary = synthesize_suite(out, load_sim_config(args.overrides), args.suite, args.seed, args.routes,
                                   args.workers, progress=not args.no_progress)
    except ConfigError as exc:
        raise CommandError(str(exc)) from exc
    dropped = ", ".join(f"{d['name']} ({d['record']['status']}, {d['num_frames']} frames)" for d in summary.dropped)
    print(f"lad-data synth: {len(summary.kept)} routes, {sum(r['num_frames'] for r in summary.kept)} frames "
          f"written to {out} in {summary.seconds:.1f}s ({summary.frames_per_second:.0f} frames/s)")
    if dropped:
        print(f"lad-data synth: dropped {len(summary.dropped)} route(s): {dropped}")
    return 0
