"""`lad-eval openloop --ckpt CKPT [--shards URLS]`: open-loop metrics of a checkpoint (JSON + Markdown + PNGs)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ckpt", required=True, help="Lightning checkpoint written by lad-train (e.g. .../last.ckpt)")
    parser.add_argument("--shards", default=None,
                        help="clip shards, brace patterns allowed (default: the checkpoint's validation shards)")
    parser.add_argument("--out", default=None, help="output folder (default: <ckpt folder>/../eval/openloop)")
    parser.add_argument("--batch-size", type=int, default=None, help="clips per batch (default: the training one)")
    parser.add_argument("--max-batches", type=int, default=None, help="stop after this many batches")
    parser.add_argument("--seed", type=int, default=None, help="diffusion noise seed (default: training.eval_seed)")
    parser.add_argument("--panels", type=int, default=4, help="qualitative Fig.-4 panels to draw")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def run(args: argparse.Namespace) -> int:
    from lad_drive.eval.openloop import evaluate_checkpoint

    out = Path(args.out) if args.out else Path(args.ckpt).resolve().parent.parent / "eval" / "openloop"
    report = evaluate_checkpoint(args.ckpt, urls=args.shards, out_dir=out, batch_size=args.batch_size,
                                 max_batches=args.max_batches, seed=args.seed, num_panels=args.panels,
                                 progress=not args.no_progress)
    m = report["metrics"]
    print(f"ADE {m['ade']:.3f} m  FDE {m['fde']:.3f} m  minADE {m['min_ade']:.3f} m  "
          f"action acc {m['action_accuracy']:.3f}  ECE {m['ece']:.3f}  ({m['num_frames']} frames)")
    print(f"report: {report['paths']['markdown']}")
    return 0
