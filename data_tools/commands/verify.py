"""`lad-data verify SHARDS`: recount, checksum and decode every sample; non-zero exit on any mismatch."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("shards", help="folder written by `lad-data pack` (with manifest.json)")
    parser.add_argument("--min-shards", type=int, default=None,
                        help="require at least this many shards per split (world_size x num_workers)")
    parser.add_argument("--no-decode", action="store_true", help="skip JPEG decoding (faster, fewer checks)")


def run(args: argparse.Namespace) -> int:
    from data_tools.verification import verify_shards

    report = verify_shards(args.shards, min_shards=args.min_shards, decode=not args.no_decode)
    for problem in report["problems"]:
        print(f"FAIL {problem}")
    status = "OK" if report["ok"] else f"{len(report['problems'])} problem(s)"
    print(f"{status}: {report['shards']} shards, {report['samples']} samples checked")
    return 0 if report["ok"] else 1
