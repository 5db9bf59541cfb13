"""`lad-data pack SRC OUT`: LMDrive/GraphPilot routes -> webdataset clip shards + manifest.json."""

from __future__ import annotations

import argparse

from lad_drive.errors import CommandError, ConfigError

CHANGES_SHOWN = 3  # per re-packed shard, name at most this many changed inputs


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("src", help="dataset root (route folders and/or <route>.tar.zst archives + side files)")
    parser.add_argument("out", help="output folder for the shards and manifest.json")
    parser.add_argument("--config", default="default", help="conf/pack/<name>.yaml or a YAML path (default: default)")
    parser.add_argument("--labeling", default="default", help="conf/labeling/<name>.yaml or a YAML path")
    parser.add_argument("--workers", type=int, default=1, help="parallel worker processes (one shard per job)")
    parser.add_argument("--seed", type=int, default=None, help="override `seed`")
    parser.add_argument("--label-source", choices=["geometric", "gt_command"], default=None,
                        help="lateral labels from the expert trajectory (default) or the dataset's gt_command")
    parser.add_argument("--instruction-table", default=None, help="an LMDrive instruction_dict.json to use instead")
    parser.add_argument("--clips-per-shard", type=int, default=None, help="override `shards.clips_per_shard`")
    parser.add_argument("--overwrite", action="store_true", help="discard whatever OUT holds and pack from scratch")
    parser.add_argument("--allow-outside-root", action="store_true",
                        help="follow navigation route_paths that are absolute or lead out of SRC with ..")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--part", default=None, metavar="I/N",
                        help="pack only part I of N (0 <= I < N; shards k with k %% N == I) into OUT, a folder of "
                             "its own; merge the N folders with `lad-data pack-merge`")


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from data_tools.packing import load_pack_config, pack_dataset
    from lad_drive.parts import parse_part

    if args.workers < 1:
        raise CommandError("--workers must be >= 1")
    part = parse_part(args.part) if args.part is not None else None
    overrides: dict = {}
    if args.seed is not None:
        overrides["seed"] = args.seed
    if args.label_source is not None:
        overrides["label_source"] = args.label_source
    if args.instruction_table is not None:
        overrides["instruction_table"] = args.instruction_table
    if args.clips_per_shard is not None:
        overrides["shards"] = {"clips_per_shard": args.clips_per_shard}
    try:
        cfg = load_pack_config(args.config, overrides, labeling=args.labeling)
        manifest = pack_dataset(args.src, args.out, cfg, workers=args.workers, progress=not args.no_progress,
                                overwrite=args.overwrite, allow_outside_root=args.allow_outside_root, part=part)
    except ConfigError as exc:
        raise CommandError(str(exc)) from exc
    console = Console()
    if part is not None:
        mine = [name for k, (name, _) in enumerate(manifest["plan"]) if k % part[1] == part[0]]
        console.print(f"part {part[0]}/{part[1]}: {len(mine)} of {len(manifest['plan'])} shards "
                      f"({manifest['run']['seconds']} s, {manifest['run']['resumed_shards']} resumed); "
                      f"merge all parts with `lad-data pack-merge OUT PART_DIR...`")
        return 0
    for split, info in manifest["splits"].items():
        console.print(f"{split}: {info['num_samples']} clips in {len(info['shards'])} shards")
    console.print(f"source clips {manifest['source_clips']} = written {manifest['written_clips']} "
                  f"+ skipped {manifest['skipped_clips']} ({manifest['run']['seconds']} s, "
                  f"{manifest['run']['resumed_shards']} shards resumed)")
    for shard in manifest["run"]["repacked_shards"]:
        changed = shard["changed"]
        more = f" and {len(changed) - CHANGES_SHOWN} more" if len(changed) > CHANGES_SHOWN else ""
        console.print(f"re-packed {shard['name']}, its source changed: {', '.join(changed[:CHANGES_SHOWN])}{more}",
                      soft_wrap=True)
    if manifest["run"]["removed_shards"]:
        console.print(f"removed shards the new plan no longer has: {', '.join(manifest['run']['removed_shards'])}",
                      soft_wrap=True)
    for reason, count in manifest["skip_reasons"].items():
        console.print(f"  skipped {count:6d}  {reason}")
    for warning in manifest["warnings"]:
        console.print(f"[yellow]warning:[/] {warning}")
    console.print(f"manifest: {args.out}/manifest.json")
    return 0
