"""`lad-data anchors SHARDS --k 20 --out DIR`: k-means anchors, normalisation box and the anchor plot."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("shards", nargs="+", help="packed folder(s), shard files, globs or brace patterns")
    parser.add_argument("--out", required=True, help="output folder (anchors.npy, anchor_stats.json, anchors.png)")
    parser.add_argument("--config", default="default", help="conf/anchors/<name>.yaml or a YAML path")
    parser.add_argument("--k", type=int, default=None, help="number of anchors (config `k`, paper 20)")
    parser.add_argument("--seed", type=int, default=None, help="k-means seed (config `seed`)")
    parser.add_argument("--split", default=None, help="split of a packed folder (config `split`, default train)")
    parser.add_argument("--margin", type=float, default=None, help="box margin in metres (config `margin_m`)")


def run(args: argparse.Namespace) -> int:
    from data_tools.anchors import fit_anchors_from_config
    from data_tools.cli_support import load_group_config, resolve_shards

    cfg = load_group_config("anchors", args.config,
                            {"k": args.k, "seed": args.seed, "split": args.split, "margin_m": args.margin})
    urls = resolve_shards(args.shards, cfg.get("split"))
    stats = fit_anchors_from_config(urls, cfg, args.out)
    low, high = stats["normalisation"]["low"], stats["normalisation"]["high"]
    print(f"{stats['k']} anchors from {stats['num_trajectories']} futures; box x [{low[0]:.2f}, {high[0]:.2f}] "
          f"y [{low[1]:.2f}, {high[1]:.2f}] m; all anchors inside: {stats['all_anchors_inside']}")
    print(f"wrote {args.out}/anchors.npy, anchor_stats.json, anchors.png")
    return 0
