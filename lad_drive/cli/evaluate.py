"""`lad-eval`: evaluation and reporting.

Each subcommand lives in its own module exposing ``add_arguments(parser)`` and ``run(args) -> int``,
imported lazily so ``lad-eval --help`` does not import torch.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from lad_drive.errors import CommandError, ConfigError

SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "openloop": ("lad_drive.eval.commands.openloop", "open-loop metrics of a checkpoint on clip shards (JSON + Markdown)"),
    "closed-loop": ("lad_drive.eval.commands.closed_loop", "drive a suite of the embedded world; leaderboard-1.0 results file"),
    "summarize": ("lad_drive.eval.commands.summarize", "merge leaderboard-1.0 results files into the paper's Tables 1 and 2"),
    "params": ("lad_drive.eval.commands.params", "parameter count per component of an experiment (JSON)"),
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lad-eval", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if only is not None and name != only:
            continue
        module = importlib.import_module(module_name)
        module.add_arguments(p)
        p.set_defaults(_module=module)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    requested = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(only=requested if requested in SUBCOMMANDS else None)
    args = parser.parse_args(argv)
    if getattr(args, "_module", None) is None:
        parser.print_help()
        return 0 if not argv or argv[0] in ("-h", "--help") else 2
    try:
        return int(args._module.run(args) or 0)
    except (CommandError, ConfigError) as exc:
        print(f"lad-eval {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
