"""`lad-data stats SHARDS`: counts per town, weather, instruction family and action, printed and plotted."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("shards", nargs="+", help="packed folder(s), shard files, globs or brace patterns")
    parser.add_argument("--split", default=None, help="only this split of a packed folder (train/val)")
    parser.add_argument("--out", default=None, help="folder for stats.json and stats.png (default: none)")


def run(args: argparse.Namespace) -> int:
    from data_tools.cli_support import resolve_shards
    from data_tools.statistics import compute_stats, plot_stats, print_stats

    stats = compute_stats(resolve_shards(args.shards, args.split), progress=True)
    print_stats(stats)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "stats.json").write_text(json.dumps(stats, indent=1))
        plot_stats(stats, out / "stats.png")
        print(f"wrote {out / 'stats.json'} and {out / 'stats.png'}")
    return 0
