"""`lad-eval closed-loop --ckpt CKPT --suite tiny`: drive a suite of the embedded world, write a LB1.0 results file.

The file lands at ``--out`` (default ``$LAD_OUTPUT_DIR/closed_loop/<suite>_seed<S>.json``) and is what
``lad-eval summarize`` reads; ``--gif`` adds one bird's-eye GIF per route next to it.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ckpt", required=True, type=Path, help="Lightning checkpoint written by lad-train")
    parser.add_argument("--suite", default="tiny",
                        help="route suite of conf/sim/suites.yaml (tiny, short, long, ...) or benchmark track of "
                             "conf/benchmark (langauto_tiny, langauto_short, langauto_long, notice, misleading)")
    parser.add_argument("--out", type=Path, default=None, help="results file (default: $LAD_OUTPUT_DIR/closed_loop/)")
    parser.add_argument("--seed", type=int, default=0, help="suite and diffusion-noise seed (one noise seed per route)")
    parser.add_argument("--gif", action="store_true", help="also write a bird's-eye GIF per route")
    parser.add_argument("--agent-config", default="default", help="conf/agent/<NAME>.yaml delta over default.yaml")
    parser.add_argument("--max-routes", type=int, default=None, help="drive only the first N routes of the suite")
    parser.add_argument("--workers", type=int, default=1,
                        help="drive routes in N processes (same results for any N; one thread each)")
    parser.add_argument("--part", default=None, metavar="I/N",
                        help="drive only routes k with k %% N == I (a SLURM array task: "
                             "$SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT); join the parts with `lad-eval merge-parts`")
    parser.add_argument("overrides", nargs="*", metavar="KEY=VALUE",
                        help="agent config overrides, e.g. controller.steer_scale=0.9")


def run(args: argparse.Namespace) -> int:
    from lad_drive.agent.config import load_agent_config
    from lad_drive.errors import CommandError
    from lad_drive.eval.closed_loop import default_results_path, run_suite
    from lad_drive.parts import parse_part

    if args.workers < 1:
        raise CommandError(f"--workers must be >= 1, got {args.workers}")
    if not args.ckpt.is_file():
        raise CommandError(f"checkpoint {args.ckpt} not found (--ckpt)")
    agent_cfg = load_agent_config(args.agent_config, args.overrides)
    out = args.out if args.out is not None else default_results_path(args.suite, args.seed)
    document = run_suite(args.ckpt, suite=args.suite, seed=args.seed, out_path=out, cfg={"agent": agent_cfg},
                         gif=args.gif, max_routes=args.max_routes, workers=args.workers,
                         part=parse_part(args.part) if args.part is not None else None)
    values = dict(zip(document["labels"], document["values"]))
    print(f"{out}: DS {values['Avg. driving score']}  RC {values['Avg. route completion']}  "
          f"IS {values['Avg. infraction penalty']}  ({document['entry_status']})")
    return 0
