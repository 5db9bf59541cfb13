"""`lad-eval summarize FILE...`: leaderboard-1.0 results files → the paper's Tables 1 and 2.

Files are grouped by track from ``TRACK=FILE`` or the word tiny/short/long in the file name; each file is one run
and runs of a track are averaged. Partial files (unfinished progress, missing records, unknown statuses) are
listed with their problems and left out of the averages unless ``--include-partial`` is given. The privileged
expert's files (``--expert``, expert files among FILE, or the ``eval/expert/`` file beside a run's
``eval/closed_loop/`` file) are the ceiling row beside the model, never part of its averages.

``--compare A B`` instead compares two results files route by route (lad_drive/eval/paired.py): the mean
difference B − A of DS / RC / IS over the routes both drove, with a paired bootstrap 95 % interval. Repeated
(``--compare A1 B1 --compare A2 B2``, e.g. one pair per training seed), the pairs pool: each pair's routes are
matched within the pair (route ids repeat across seeds' runs) and the interval is over all of them.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="*", metavar="[TRACK=]FILE", help="leaderboard-1.0 results JSON files")
    parser.add_argument("--compare", nargs=2, type=Path, metavar=("A", "B"), action="append", default=None,
                        help="paired comparison of two results files on their shared routes (difference B - A); "
                             "repeat it to pool several pairs (e.g. one per seed)")
    parser.add_argument("--resamples", type=int, default=10000, help="bootstrap resamples of --compare")
    parser.add_argument("--seed", type=int, default=0, help="bootstrap seed of --compare")
    parser.add_argument("--format", choices=("markdown", "latex", "json"), default="markdown", help="output format")
    parser.add_argument("--include-partial", action="store_true",
                        help="average partial files too (they are still marked as partial)")
    parser.add_argument("--out", type=Path, default=None, help="also write the output to this file")
    parser.add_argument("--method", default="LAD-Drive", help="row label of Table 1 (markdown / latex)")
    parser.add_argument("--expert", nargs="+", action="extend", default=[], metavar="[TRACK=]FILE",
                        help="the privileged expert's results files: its DS / RC / IS row beside the model's")
    parser.add_argument("--no-find-expert", action="store_true",
                        help="do not look for eval/expert/<name> beside each eval/closed_loop/<name> file")


def _write(text: str, out: Path | None) -> None:
    sys.stdout.write(text)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text, encoding="utf-8")


def run_compare(args: argparse.Namespace) -> int:
    from lad_drive.errors import CommandError
    from lad_drive.eval.leaderboard import read_results
    from lad_drive.eval.paired import (
        BootstrapSettings,
        compare_route_scores,
        comparison_markdown,
        route_scores,
        shared_routes,
    )

    if args.files:
        raise CommandError("lad-eval summarize: give either results files or --compare A B, not both")
    if args.format == "latex":
        raise CommandError("lad-eval summarize --compare prints markdown or json, not latex")
    settings = BootstrapSettings(resamples=args.resamples, seed=args.seed)
    pooled_a: dict[str, dict[str, float]] = {}
    pooled_b: dict[str, dict[str, float]] = {}
    only_a = only_b = 0
    for index, pair in enumerate(args.compare):
        a, b = (read_results(path) for path in pair)
        for results in (a, b):
            if results.partial:
                print(f"lad-eval summarize: warning: {results.path} is partial ({'; '.join(results.problems)}); "
                      "compared on the routes it has", file=sys.stderr)
        scores_a, scores_b = route_scores(a), route_scores(b)
        shared_routes(scores_a, scores_b, (str(a.path), str(b.path)))  # every pair must share routes, not only the pool
        only_a, only_b = only_a + len(scores_a.keys() - scores_b.keys()), only_b + len(scores_b.keys() - scores_a.keys())
        prefix = f"{index}:" if len(args.compare) > 1 else ""  # the same route id in two pairs is two routes
        pooled_a.update({prefix + route: v for route, v in scores_a.items()})
        pooled_b.update({prefix + route: v for route, v in scores_b.items()})
    comparison = compare_route_scores(pooled_a, pooled_b, settings)
    if len(args.compare) > 1:
        comparison["pairs"] = len(args.compare)
        name_a = f"{len(args.compare)} A files ({', '.join(str(pair[0]) for pair in args.compare)})"
        name_b = f"{len(args.compare)} B files ({', '.join(str(pair[1]) for pair in args.compare)})"
    else:
        name_a, name_b = (str(path) for path in args.compare[0])
    if args.format == "json":
        _write(json.dumps(comparison, indent=2) + "\n", args.out)
    else:
        _write(comparison_markdown(comparison, name_a, name_b, only_a, only_b), args.out)
    return 0


def run(args: argparse.Namespace) -> int:
    from lad_drive.errors import CommandError
    from lad_drive.eval.summarize import summarize_files, to_latex, to_markdown

    if args.compare is not None:
        return run_compare(args)
    if not args.files:
        raise CommandError("lad-eval summarize: give results files (or --compare A B)")
    summary = summarize_files(args.files, include_partial=args.include_partial, expert=args.expert,
                              find_expert=not args.no_find_expert)
    if args.format == "json":
        text = json.dumps(summary, indent=2) + "\n"
    elif args.format == "latex":
        text = to_latex(summary, args.method)
    else:
        text = to_markdown(summary, args.method)
    _write(text, args.out)
    for name in summary["excluded"]:
        problems = "; ".join(summary["runs"][name]["problems"])
        print(f"lad-eval summarize: warning: {name} is partial and was not averaged ({problems})", file=sys.stderr)
    if not summary["table"]:
        print("lad-eval summarize: warning: every file is partial; no averages (use --include-partial)",
              file=sys.stderr)
    return 0
