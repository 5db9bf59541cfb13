"""``python -m lad_drive.reproduce [--config default|quick] [--dry-run | --report-only] [KEY=VALUE ...]`` (what `make reproduce` runs)."""

from __future__ import annotations

import argparse
import sys

from lad_drive.errors import CommandError, ConfigError


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lad_drive.reproduce", description=__doc__)
    parser.add_argument("--config", default="default", help="study config in conf/reproduce/ (default, quick) or a path")
    parser.add_argument("--dry-run", action="store_true", help="print every command of the study and exit")
    parser.add_argument("--report-only", action="store_true",
                        help="run no step: aggregate the finished runs of the study folder into the results page")
    parser.add_argument("--study-dir", default=None, help="study folder (default: $LAD_OUTPUT_DIR/<output_subdir>)")
    parser.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="study config overrides, e.g. seeds=[1,2]")
    args = parser.parse_args(argv)
    try:
        from lad_drive.reproduce.config import load_study_config
        from lad_drive.reproduce.driver import run_study

        cfg = load_study_config(args.config, args.overrides)
        run_study(cfg, study_dir=args.study_dir, dry_run=args.dry_run, report_only=args.report_only)
    except (ConfigError, CommandError) as exc:
        print(f"reproduce: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
