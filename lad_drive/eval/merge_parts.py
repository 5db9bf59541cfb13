"""`lad-eval merge-parts`: the n part files of one closed-loop run (`lad-eval closed-loop --part i/n`, one SLURM
array task each) joined into the results file a single run writes — the same records in suite order, the same
global record, progress and entry status — so `lad-eval summarize` and `--compare` read it as one run.

A merge refuses parts that do not fit together (another suite, seed or checkpoint, another n, a part missing or
given twice, a part still running): a silently short file would score as a complete run.
"""

from __future__ import annotations

import json
from pathlib import Path

from lad_drive.errors import CommandError
from lad_drive.eval.leaderboard import read_results, results_document, write_results

# What every part must agree on (lad_drive.eval.closed_loop.run_suite's "lad_drive" block).
IDENTITY_KEYS = ("world", "suite", "seed", "checkpoint", "suite_routes")
PART_KEYS = ("part", "route_indices", "suite_routes")


def _read_part(path: Path) -> dict:
    results = read_results(path)  # malformed files raise here
    if results.partial:
        raise CommandError(f"{path} is partial ({'; '.join(results.problems)}): finish or re-run that part first")
    document = json.loads(Path(path).read_text())
    block = document.get("lad_drive") or {}
    if "part" not in block or "route_indices" not in block:
        raise CommandError(f"{path} is not a part file: write it with `lad-eval closed-loop --part i/n`")
    return document


def merge_part_documents(documents: list[dict], names: list[str] | None = None) -> dict:
    """The single-run document of ``documents`` (part files' contents, any order)."""
    names = names or [f"part file {k}" for k in range(len(documents))]
    if not documents:
        raise CommandError("merge-parts needs the part files of one run")
    blocks = [d["lad_drive"] for d in documents]
    for key in (*IDENTITY_KEYS, "sensors"):
        values = {json.dumps(d.get("sensors") if key == "sensors" else b.get(key)) for d, b in zip(documents, blocks)}
        if len(values) > 1:
            raise CommandError(f"the part files differ in {key!r} ({', '.join(sorted(values))}): not one run")
    count = int(blocks[0]["part"][1])
    seen = sorted(int(b["part"][0]) for b in blocks)
    if any(int(b["part"][1]) != count for b in blocks) or seen != list(range(count)):
        raise CommandError(f"expected parts 0..{count - 1} of {count} once each, got {seen} "
                           f"({', '.join(names)})")
    by_index: dict[int, dict] = {}
    for document, block in zip(documents, blocks):
        for index, record in zip(block["route_indices"], document["_checkpoint"]["records"]):
            by_index[int(index)] = record
    total = int(blocks[0]["suite_routes"])
    if sorted(by_index) != list(range(total)):
        raise CommandError(f"the parts cover routes {sorted(by_index)}, not 0..{total - 1} of the suite")
    extra = {k: v for k, v in blocks[0].items() if k not in PART_KEYS and k != "noise_seeds"}
    seeds = {route: seed for block in blocks for route, seed in block["noise_seeds"].items()}
    records = [by_index[k] for k in range(total)]
    extra["noise_seeds"] = {r["route_id"]: seeds[r["route_id"]] for r in records}
    return results_document(records, total, documents[0].get("sensors"), extra)


def merge_part_files(paths: list[str | Path], out: str | Path) -> dict:
    """Read, check and merge the part files ``paths``; write and return the merged document at ``out``."""
    documents = [_read_part(Path(p)) for p in paths]
    document = merge_part_documents(documents, [str(p) for p in paths])
    write_results(out, document)
    return document
