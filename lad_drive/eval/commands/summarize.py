"""`lad-eval summarize FILE...`: leaderboard-1.0 results files → the paper's Tables 1 and 2.

Files are grouped by track from ``TRACK=FILE`` or the word tiny/short/long in the file name; each file is one run
and runs of a track are averaged. Partial files (unfinished progress, missing records, unknown statuses) are
listed with their problems and left out of the averages unless ``--include-partial`` is given.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", metavar="[TRACK=]FILE", help="leaderboard-1.0 results JSON files")
    parser.add_argument("--format", choices=("markdown", "latex", "json"), default="markdown", help="output format")
    parser.add_argument("--include-partial", action="store_true",
                        help="average partial files too (they are still marked as partial)")
    parser.add_argument("--out", type=Path, default=None, help="also write the output to this file")
    parser.add_argument("--method", default="LAD-Drive", help="row label of Table 1 (markdown / latex)")


def run(args: argparse.Namespace) -> int:
    from lad_drive.eval.summarize import summarize_files, to_latex, to_markdown

    summary = summarize_files(args.files, include_partial=args.include_partial)
    if args.format == "json":
        text = json.dumps(summary, indent=2) + "\n"
    elif args.format == "latex":
        text = to_latex(summary, args.method)
    else:
        text = to_markdown(summary, args.method)
    sys.stdout.write(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text, encoding="utf-8")
    for name in summary["excluded"]:
        problems = "; ".join(summary["runs"][name]["problems"])
        print(f"lad-eval summarize: warning: {name} is partial and was not averaged ({problems})", file=sys.stderr)
    if not summary["table"]:
        print("lad-eval summarize: warning: every file is partial; no averages (use --include-partial)",
              file=sys.stderr)
    return 0
