"""A tiny subcommand framework shared by `lad-data` and `lad-eval`.

Each subcommand is a module exposing ``add_arguments(parser)`` and ``run(args) -> int``. Only the module of the
requested subcommand is imported, so ``--help`` stays fast and one subcommand's heavy dependencies never slow
down another. User-facing errors (the exception types passed in) become one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Mapping


def build_parser(prog: str, description: str, subcommands: Mapping[str, tuple[str, str]],
                 only: str | None = None) -> argparse.ArgumentParser:
    """A parser listing every subcommand; the arguments of ``only`` (None: of none) are imported and added."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in subcommands.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name != only:
            continue
        module = importlib.import_module(module_name)
        module.add_arguments(p)
        p.set_defaults(_module=module)
    return parser


def run_subcommand(prog: str, description: str, subcommands: Mapping[str, tuple[str, str]],
                   user_errors: tuple[type[BaseException], ...], argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    requested = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(prog, description, subcommands, only=requested if requested in subcommands else None)
    args = parser.parse_args(argv)
    if getattr(args, "_module", None) is None:
        parser.print_help()
        return 0 if not argv or argv[0] in ("-h", "--help") else 2
    try:
        return int(args._module.run(args) or 0)
    except user_errors as exc:
        print(f"{prog} {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog} {args.command}: interrupted", file=sys.stderr)
        return 130
