"""`lad-eval merge-parts --out FILE PART...`: join the part files of one closed-loop run (`lad-eval closed-loop
--part i/n`, e.g. one SLURM array task each) into the results file a single run writes."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("parts", nargs="+", type=Path, help="the n part files (any order)")
    parser.add_argument("--out", required=True, type=Path, help="merged results file (e.g. <suite>_seed<S>.json)")


def run(args: argparse.Namespace) -> int:
    from lad_drive.eval.merge_parts import merge_part_files

    document = merge_part_files(args.parts, args.out)
    values = dict(zip(document["labels"], document["values"]))
    print(f"{args.out}: {len(args.parts)} parts, {document['_checkpoint']['progress'][1]} routes: "
          f"DS {values['Avg. driving score']}  RC {values['Avg. route completion']}  "
          f"IS {values['Avg. infraction penalty']}  ({document['entry_status']})")
    return 0
