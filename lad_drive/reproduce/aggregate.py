"""Collect every run's evaluation files and aggregate them per table row as mean ± std over seeds, with the
expert's ceiling row and each row's paired difference to the reference row (the routes decide, not the seeds)."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from lad_drive.reproduce.plan import (
    StudyRun,
    closed_loop_path,
    expert_path,
    intent_path,
    multimodal_path,
    openloop_path,
    run_dir,
    sitting_tables,
    suites_for,
    unique_runs,
)

# (column name, key in openloop.json "metrics", lower is better)
OPENLOOP_COLUMNS: tuple[tuple[str, str], ...] = (
    ("L2 avg (m)", "l2_avg"), ("ADE (m)", "ade"), ("FDE (m)", "fde"), ("minADE (m)", "min_ade"),
    ("action acc", "action_accuracy"), ("ECE", "ece"),
)
CLOSED_LOOP_LABELS: tuple[tuple[str, str], ...] = (
    ("DS", "Avg. driving score"), ("RC", "Avg. route completion"), ("IS", "Avg. infraction penalty"),
)
MULTIMODAL_COLUMN = "mode-averaging rate"
# (column name, key in the intent stage's intent.json): does the decoder follow p̂, does p̂ follow the instruction.
INTENT_COLUMNS: tuple[tuple[str, str], ...] = (("spread (m)", "counterfactual_spread_m"),
                                               ("flip rate", "instruction_flip_rate"))
# Metrics of p̂: meaningless for a row whose action decoder never trains (every stage has λ_action = 0, e.g. the
# regression baseline, which has no action head in LMDrive; or a row without "Lat. Act.", whose decoder does not
# read p̂ and whose action head is therefore not supervised), so such rows show "–".
ACTION_KEYS = frozenset({"action_accuracy", "ece", "instruction_flip_rate"})


def action_head_trained(study_dir: str | Path, run: StudyRun) -> bool:
    """Whether the run's action head learns: some curriculum stage weighs the action loss and the model supervises
    it (``model.action_decoder.supervised``, auto: a diffusion decoder conditioned on p̂); True if unknown."""
    from lad_drive.models.lad_drive_model import supervises_action_head  # the model's own rule (torch: lazily)

    resolved = run_dir(study_dir, run) / "resolved_config.yaml"
    if not resolved.is_file():
        return True
    cfg = OmegaConf.load(resolved)
    stages = OmegaConf.select(cfg, "training.curriculum.stages") or []
    weighted = not stages or any(float(stage.get("lambda_action", 0.0)) > 0 for stage in stages)
    return weighted and supervises_action_head(OmegaConf.select(cfg, "model") or OmegaConf.create({}))


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def _number(value) -> float | None:
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def run_metrics(study_dir: str | Path, run: StudyRun, suites: Sequence[str]) -> dict[str, float | None]:
    """Flat ``{column: value}`` of one run (None where the file or value is missing)."""
    out: dict[str, float | None] = {}
    openloop = _read_json(openloop_path(study_dir, run)) or {}
    metrics = openloop.get("metrics", {})
    untrained_action_head = not action_head_trained(study_dir, run)
    for column, key in OPENLOOP_COLUMNS:
        out[column] = None if untrained_action_head and key in ACTION_KEYS else _number(metrics.get(key))
    intent = _read_json(intent_path(study_dir, run)) or {}
    for column, key in INTENT_COLUMNS:
        out[column] = None if untrained_action_head and key in ACTION_KEYS else _number(intent.get(key))
    for suite in suites:
        out.update(_closed_loop_cells(closed_loop_path(study_dir, run, suite), suite))
    mm = _read_json(multimodal_path(study_dir, run)) or {}
    out[MULTIMODAL_COLUMN] = _number(mm.get("mode_averaging_rate"))
    return out


def _closed_loop_cells(path: Path, suite: str) -> dict[str, float | None]:
    document = _read_json(path) or {}
    values = dict(zip(document.get("labels", []), document.get("values", [])))
    return {f"{suite} {short}": _number(values.get(label)) for short, label in CLOSED_LOOP_LABELS}


def mean_std(values: Sequence[float | None]) -> tuple[float | None, float | None, int]:
    """(mean, sample std (ddof 1; 0 for one value), count) over the values that exist."""
    present = [float(v) for v in values if v is not None]
    if not present:
        return None, None, 0
    mean = sum(present) / len(present)
    if len(present) == 1:
        return mean, 0.0, 1
    var = sum((v - mean) ** 2 for v in present) / (len(present) - 1)
    return mean, math.sqrt(var), len(present)


def format_cell(mean: float | None, std: float | None, digits: int = 3, n: int = 2) -> str:
    """``mean ± std``; a single seed has no spread, so it prints the value alone."""
    if mean is None:
        return "–"
    return f"{mean:.{digits}f}" if n < 2 else f"{mean:.{digits}f} ± {std:.{digits}f}"


def aggregate(cfg: DictConfig, runs: Sequence[StudyRun], per_run: Mapping[str, Mapping[str, float | None]],
              study_dir: str | Path | None = None) -> dict:
    """``{table: {"title", "columns", "rows": [{"experiment", "label", "seeds", "cells": {column: [mean, std, n]}}],
    "paired": [...]}}`` of this sitting's tables (``only_tables``); with ``study_dir``, the expert's ceiling row
    (when the study drove it) and each row's paired closed-loop difference to ``paired_reference``
    (:func:`paired_rows`)."""
    tables: dict = {}
    for table in sitting_tables(cfg):
        spec = cfg.tables[table]
        suites = suites_for(cfg, table)
        columns = [c for c, _ in OPENLOOP_COLUMNS] + [c for c, _ in INTENT_COLUMNS] + \
            [f"{s} {m}" for s in suites for m, _ in CLOSED_LOOP_LABELS]
        if cfg.multimodal.enabled:
            columns.append(MULTIMODAL_COLUMN)
        rows = []
        for experiment, label in spec.rows:
            mine = [r for r in runs if r.table == table and r.experiment == experiment]
            cells = {c: list(mean_std([per_run.get(r.name, {}).get(c) for r in mine])) for c in columns}
            rows.append({"experiment": str(experiment), "label": str(label), "seeds": [r.seed for r in mine],
                         "cells": cells})
        if study_dir is not None and cfg.get("expert"):
            seeds = [int(s) for s in cfg.seeds]
            per_seed = [{k: v for s in suites for k, v in _closed_loop_cells(expert_path(study_dir, s, seed), s).items()}
                        for seed in seeds]
            cells = {c: list(mean_std([cell.get(c) for cell in per_seed])) for c in columns}
            rows.append({"experiment": "expert", "label": "Privileged expert (ceiling, same routes)", "seeds": seeds,
                         "cells": cells})
        tables[table] = {"title": str(spec.title), "columns": columns, "rows": rows,
                         "paired": paired_rows(cfg, table, runs, study_dir) if study_dir is not None else []}
    return tables


def pooled_route_scores(study_dir: str | Path, runs: Sequence[StudyRun], suite: str) -> dict[str, dict[str, float]]:
    """{route_id: {DS, RC, IS}} over the runs' (seeds') results files on ``suite``: each seed drives its own routes
    (their ids carry the seed), so the seeds' routes pool into one sample."""
    from lad_drive.errors import CommandError
    from lad_drive.eval.leaderboard import read_results
    from lad_drive.eval.paired import route_scores

    pooled: dict[str, dict[str, float]] = {}
    for run in runs:
        path = closed_loop_path(study_dir, run, suite)
        try:
            pooled.update(route_scores(read_results(path)))
        except CommandError:  # missing or unreadable (`lad-eval summarize FILE` names why): its routes are not paired
            continue
    return pooled


def paired_rows(cfg: DictConfig, table: str, runs: Sequence[StudyRun], study_dir: str | Path) -> list[dict]:
    """Per row and suite: the mean closed-loop difference row − reference over the routes both drove (every seed's
    routes pooled) with its 95 % bootstrap interval (lad_drive/eval/paired.py); ``[]`` without a reference run.

    The reference is the trained model ``paired_reference`` names, wherever it appears: a table that shows it under
    another row name (``same_as``, e.g. Table 4's d = 128 row) pairs against it too, and that row is not paired
    with itself."""
    from lad_drive.eval.paired import compare_route_scores

    reference = str(cfg.get("paired_reference") or "")
    references = unique_runs([r for r in runs if r.source == reference])
    spec = cfg.tables[table]
    mine = {str(e): [r for r in runs if r.table == table and r.experiment == str(e)] for e, _ in spec.rows}
    if not reference or not references:
        return []
    suites = suites_for(cfg, table)
    pooled_reference = {suite: pooled_route_scores(study_dir, references, suite) for suite in suites}
    out = []
    for experiment, label in spec.rows:
        if any(r.source == reference for r in mine[str(experiment)]):
            continue
        entry: dict = {"experiment": str(experiment), "label": str(label), "reference": reference, "suites": {}}
        for suite in suites:
            b = pooled_route_scores(study_dir, mine[str(experiment)], suite)
            if set(pooled_reference[suite]) & set(b):
                entry["suites"][suite] = compare_route_scores(pooled_reference[suite], b)
        out.append(entry)
    return out


def paired_markdown(table: Mapping, metrics: Sequence[str] = ("DS", "RC", "IS")) -> str:
    """Each row against the reference, route by route: ``mean difference [95 % CI]``, bold where the interval
    excludes 0 (decided); empty when the table has no paired comparisons."""
    from lad_drive.eval.paired import decided

    entries = table.get("paired") or []
    suites = list(dict.fromkeys(s for e in entries for s in e["suites"]))
    if not suites:
        return ""
    header = [f"{s} Δ{m}" for s in suites for m in metrics]
    lines = [f"Paired against `{entries[0]['reference']}` (row − reference over the routes both drove, every seed's "
             "routes pooled; 95 % bootstrap interval over routes; **bold** = decided, the interval excludes 0):", "",
             f"| row | experiment | routes ({' / '.join(suites)}) | " + " | ".join(header) + " |",
             "|---|---|---|" + "---|" * len(header)]
    for entry in entries:
        cells, routes = [], []
        for suite in suites:
            comparison = entry["suites"].get(suite)
            routes.append(str(comparison["routes"]) if comparison else "–")
            for metric in metrics:
                if comparison is None:
                    cells.append("–")
                    continue
                e, digits = comparison[metric], 3 if metric == "IS" else 1
                text = f"{e['mean_difference']:+.{digits}f} [{e['ci95'][0]:+.{digits}f}, {e['ci95'][1]:+.{digits}f}]"
                cells.append(f"**{text}**" if decided(e) else text)
        lines.append(f"| {entry['label']} | `{entry['experiment']}` | {' / '.join(routes)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def markdown_table(table: Mapping, columns: Sequence[str] | None = None) -> str:
    """One Markdown table: a row per experiment, ``mean ± std`` per column, ``n`` = seeds with results."""
    columns = list(columns or table["columns"])
    lines = ["| row | experiment | n | " + " | ".join(columns) + " |", "|---|---|---|" + "---|" * len(columns)]
    for row in table["rows"]:
        n = max((cell[2] for cell in row["cells"].values()), default=0)
        cells = [format_cell(*row["cells"][c][:2], n=row["cells"][c][2]) for c in columns]
        lines.append(f"| {row['label']} | `{row['experiment']}` | {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
