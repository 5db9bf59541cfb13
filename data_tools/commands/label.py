"""`lad-data label SRC --out DIR`: lateral/longitudinal meta-action labels from the expert trajectory,
with a confusion matrix against the dataset's gt_command (confusion.json + confusion.png)."""

from __future__ import annotations

import argparse

from lad_drive.errors import CommandError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("src", help="dataset root (route folders and/or .tar.zst archives + side files)")
    parser.add_argument("--out", required=True, help="output folder (labels.jsonl, confusion.json, confusion.png)")
    parser.add_argument("--config", default="default", help="conf/labeling/<name>.yaml or a YAML path")
    parser.add_argument("--turn-heading-deg", type=float, default=None, help="override `turn_heading_deg`")
    parser.add_argument("--lane-change-offset-m", type=float, default=None, help="override `lane_change_offset_m`")


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from data_tools.cli_support import load_group_config
    from data_tools.labeling import LabelingConfig
    from data_tools.route_labels import agreement_table, label_routes
    from lad_drive.constants import LATERAL_ACTION_SHORT

    cfg = load_group_config("labeling", args.config, {"turn_heading_deg": args.turn_heading_deg,
                                                      "lane_change_offset_m": args.lane_change_offset_m})
    try:
        labeling = LabelingConfig.from_config(cfg)
    except (TypeError, ValueError) as exc:
        raise CommandError(str(exc)) from exc
    summary = label_routes(args.src, args.out, labeling)
    table = Table(title="gt_command (rows) vs geometric label (columns)")
    table.add_column("gt")
    for name in (*LATERAL_ACTION_SHORT, "?"):
        table.add_column(name, justify="right")
    for name, row in zip(LATERAL_ACTION_SHORT, summary["confusion"]["matrix"]):
        table.add_row(name, *(str(v) for v in row))
    console = Console()
    console.print(table)
    agreement = summary["agreement"]
    console.print(f"{summary['routes']} routes, {summary['frames']} frames; agreement "
                  f"{'n/a' if agreement is None else f'{agreement:.1%}'}; skipped routes: {len(summary['skipped_routes'])}")
    plan = agreement_table(summary)
    if plan:
        console.print("agreement with the route plan's manoeuvre (embedded world), per planned class:")
        console.print(plan, markup=False, highlight=False)
    console.print(f"wrote {args.out}/labels.jsonl, confusion.json, confusion.png")
    return 0
