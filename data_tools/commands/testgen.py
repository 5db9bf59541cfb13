"""`lad-data testgen OUT`: small LMDrive-layout routes with known trajectories (tests, demos)."""

from __future__ import annotations

import argparse

from lad_drive.errors import CommandError


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got {text!r}") from exc
    return w, h


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", help="dataset root to write (route folders + side files)")
    parser.add_argument("--routes", type=int, default=7, help="number of routes (the 7 manoeuvres cycle; default 7)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (start poses, images, LiDAR)")
    parser.add_argument("--image-size", type=_size, default=(800, 600),
                        help="WIDTHxHEIGHT of each of the 4 views inside rgb_full (default 800x600, as LMDrive)")
    parser.add_argument("--lidar-points", type=int, default=2000, help="points per half sweep")
    parser.add_argument("--scene-graph", action="store_true", help="also write GraphPilot scene_graph/%%04d.json")
    parser.add_argument("--archives", action="store_true", help="write <route>.tar.zst archives instead of folders")


def run(args: argparse.Namespace) -> int:
    from data_tools.testgen import generate_routes

    if args.routes < 1:
        raise CommandError("--routes must be >= 1")
    if min(args.image_size) < 16:
        raise CommandError("--image-size must be at least 16x16 per view")
    routes = generate_routes(args.out, args.routes, seed=args.seed, image_size=args.image_size,
                             lidar_points=args.lidar_points, scene_graph=args.scene_graph, archives=args.archives)
    for r in routes:
        print(f"{r.name}  {r.maneuver:18s} {r.num_frames} frames  town {r.town} weather {r.weather}")
    print(f"wrote {len(routes)} routes and the side files to {args.out}")
    return 0
