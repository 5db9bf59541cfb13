"""`lad-eval`: evaluation and reporting.

Each subcommand lives in its own module exposing ``add_arguments(parser)`` and ``run(args) -> int``,
imported lazily so ``lad-eval --help`` does not import torch.
"""

from __future__ import annotations

import sys

from lad_drive.errors import CommandError, ConfigError
from lad_drive.subcommands import run_subcommand

SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "openloop": ("lad_drive.eval.commands.openloop", "open-loop metrics of a checkpoint on clip shards (JSON + Markdown)"),
    "closed-loop": ("lad_drive.eval.commands.closed_loop", "drive a suite of the embedded world; leaderboard-1.0 results file"),
    "expert": ("lad_drive.eval.commands.expert", "drive a suite with the privileged expert (the ceiling); results file"),
    "merge-parts": ("lad_drive.eval.commands.merge_parts", "join the part files of one closed-loop run (--part i/n)"),
    "summarize": ("lad_drive.eval.commands.summarize", "merge leaderboard-1.0 results files into the paper's Tables 1 and 2"),
    "params": ("lad_drive.eval.commands.params", "parameter count per component of an experiment (JSON)"),
}


def main(argv: list[str] | None = None) -> int:
    return run_subcommand("lad-eval", __doc__.splitlines()[0], SUBCOMMANDS, (CommandError, ConfigError), argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
