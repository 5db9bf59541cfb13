"""`lad-data cache-features OUT [OVERRIDE ...]`: run the frozen vision encoder once, write feature shards.

The encoder, its weights and the shards come from the training config composed with the given Hydra overrides
(e.g. ``experiment=tiny model.vision_encoder.checkpoint=outputs/tiny/encoder/encoder.pt``). Finetune on the
result with ``lad-train ... data.features_dir=OUT``; training refuses the cache if its encoder weights differ.
"""

from __future__ import annotations

import argparse

from lad_drive.errors import CommandError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", help="output folder for the feature shards and manifest.json")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of conf/train.yaml (experiment=..., model...)")
    parser.add_argument("--splits", nargs="+", default=["train", "val"], choices=["train", "val"],
                        help="which shard sets to cache (default: train val)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def run(args: argparse.Namespace) -> int:
    from lad_drive.config import compose
    from lad_drive.errors import ConfigError

    try:
        from hydra.errors import HydraException

        cfg = compose(list(args.overrides))
    except HydraException as exc:
        raise CommandError(f"bad override: {str(exc).splitlines()[0]}") from None
    from lad_drive.data.feature_cache import read_cache_manifest
    from lad_drive.training.feature_cache import build_feature_cache

    try:
        manifest = build_feature_cache(cfg, args.out, splits=args.splits, progress=not args.no_progress)
        info = read_cache_manifest(args.out)
    except ConfigError as exc:
        raise CommandError(str(exc)) from None
    clips = sum(s["count"] for s in info["shards"])
    print(f"cached {clips} clips in {len(info['shards'])} shards; encoder sha256 {info['encoder_sha256'][:12]}…")
    print(f"manifest: {manifest}")
    return 0
