"""`lad-eval expert --suite tiny --seed S`: the privileged expert on a suite's routes, through the same scorer.

The ceiling beside a model: the same routes a model's ``lad-eval closed-loop --suite tiny --seed S`` drives (a
suite's routes depend on the suite and the seed only), the same LB1.0 results file, read by ``lad-eval summarize``.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--suite", default="tiny", help="route suite or benchmark track (as lad-eval closed-loop)")
    parser.add_argument("--seed", type=int, default=0, help="the suite seed of the model runs it is the ceiling of")
    parser.add_argument("--out", type=Path, default=None,
                        help="results file (default: $LAD_OUTPUT_DIR/expert/<suite>_seed<S>.json)")
    parser.add_argument("--max-routes", type=int, default=None, help="drive only the first N routes of the suite")


def run(args: argparse.Namespace) -> int:
    import os

    from lad_drive.eval.closed_loop import default_results_path
    from lad_drive.eval.expert import run_expert_suite

    out = args.out if args.out is not None else default_results_path(
        args.suite, args.seed, Path(os.environ.get("LAD_OUTPUT_DIR", "outputs")) / "expert")
    document = run_expert_suite(args.suite, seed=args.seed, out_path=out, max_routes=args.max_routes)
    values = dict(zip(document["labels"], document["values"]))
    print(f"{out}: expert DS {values['Avg. driving score']}  RC {values['Avg. route completion']}  "
          f"IS {values['Avg. infraction penalty']}")
    return 0
