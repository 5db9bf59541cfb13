"""`lad-data`: the dataset command line.

Each subcommand lives in its own module exposing ``add_arguments(parser)`` and ``run(args) -> int``.
Modules are imported lazily so ``lad-data --help`` stays fast and a heavy dependency of one
subcommand never slows down another.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from data_tools.errors import CommandError

# name -> (module, one-line help). Keep alphabetical within each group.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "pack": ("data_tools.commands.pack", "LMDrive/GraphPilot routes -> webdataset clip shards + manifest"),
    "label": ("data_tools.commands.label", "label lateral meta-actions from expert trajectories; confusion vs gt_command"),
    "anchors": ("data_tools.commands.anchors", "k-means trajectory anchors + normalisation statistics"),
    "verify": ("data_tools.commands.verify", "recount, checksum and decode every sample of a shard set"),
    "stats": ("data_tools.commands.stats", "counts per town, weather, instruction family and action (+ plots)"),
    "synth": ("data_tools.commands.synth", "collect LMDrive-layout routes in the embedded highway-env world"),
    "testgen": ("data_tools.commands.testgen", "write small LMDrive-layout routes with known trajectories (tests, demos)"),
    "cache-features": ("data_tools.commands.cache_features", "run the frozen vision encoder once, write feature shards"),
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lad-data", description=__doc__.splitlines()[0])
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
    # Only import the module of the requested subcommand.
    requested = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(only=requested if requested in SUBCOMMANDS else None)
    args = parser.parse_args(argv)
    if getattr(args, "_module", None) is None:
        parser.print_help()
        return 0 if not argv or argv[0] in ("-h", "--help") else 2
    try:
        return int(args._module.run(args) or 0)
    except CommandError as exc:
        print(f"lad-data {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"lad-data {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
