"""`lad-data pack-merge OUT PART_DIR...`: the folders of `lad-data pack --part i/n` -> one shard folder + manifest."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", help="output folder: the merged shards and manifest.json")
    parser.add_argument("parts", nargs="+", metavar="PART_DIR", help="the folders of all N parts (any order)")
    parser.add_argument("--copy", action="store_true", help="copy the shards instead of moving them")
    parser.add_argument("--overwrite", action="store_true", help="discard whatever OUT holds first")


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from data_tools.packing import merge_pack_parts

    manifest = merge_pack_parts(args.out, args.parts, overwrite=args.overwrite, copy=args.copy)
    console = Console()
    for split, info in manifest["splits"].items():
        console.print(f"{split}: {info['num_samples']} clips in {len(info['shards'])} shards")
    console.print(f"merged {manifest['run']['parts']} parts: source clips {manifest['source_clips']} = written "
                  f"{manifest['written_clips']} + skipped {manifest['skipped_clips']}")
    console.print(f"manifest: {args.out}/manifest.json")
    return 0
