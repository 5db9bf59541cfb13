"""Collect every run's evaluation files and aggregate them per table row as mean ± std over seeds."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from lad_drive.reproduce.plan import StudyRun, closed_loop_path, multimodal_path, openloop_path, run_dir

# (column name, key in openloop.json "metrics", lower is better)
OPENLOOP_COLUMNS: tuple[tuple[str, str], ...] = (
    ("L2 avg (m)", "l2_avg"), ("ADE (m)", "ade"), ("FDE (m)", "fde"), ("minADE (m)", "min_ade"),
    ("action acc", "action_accuracy"), ("ECE", "ece"),
)
CLOSED_LOOP_LABELS: tuple[tuple[str, str], ...] = (
    ("DS", "Avg. driving score"), ("RC", "Avg. route completion"), ("IS", "Avg. infraction penalty"),
)
MULTIMODAL_COLUMN = "mode-averaging rate"
# Metrics of p̂: meaningless for a row whose action decoder never trains (every stage has λ_action = 0, e.g. the
# regression baseline, which has no action head in LMDrive), so such rows show "–".
ACTION_KEYS = frozenset({"action_accuracy", "ece"})


def action_head_trained(study_dir: str | Path, run: StudyRun) -> bool:
    """Whether any curriculum stage of the run's resolved config gives the action loss a weight (True if unknown)."""
    resolved = run_dir(study_dir, run) / "resolved_config.yaml"
    if not resolved.is_file():
        return True
    stages = OmegaConf.select(OmegaConf.load(resolved), "training.curriculum.stages") or []
    return not stages or any(float(stage.get("lambda_action", 0.0)) > 0 for stage in stages)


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
    for suite in suites:
        document = _read_json(closed_loop_path(study_dir, run, suite)) or {}
        values = dict(zip(document.get("labels", []), document.get("values", [])))
        for short, label in CLOSED_LOOP_LABELS:
            out[f"{suite} {short}"] = _number(values.get(label))
    mm = _read_json(multimodal_path(study_dir, run)) or {}
    out[MULTIMODAL_COLUMN] = _number(mm.get("mode_averaging_rate"))
    return out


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


def aggregate(cfg: DictConfig, runs: Sequence[StudyRun], per_run: Mapping[str, Mapping[str, float | None]]) -> dict:
    """``{table: {"title", "columns", "rows": [{"experiment", "label", "seeds", "cells": {column: [mean, std, n]}}]}}``."""
    suites = [str(s) for s in cfg.suites]
    columns = [c for c, _ in OPENLOOP_COLUMNS] + [f"{s} {m}" for s in suites for m, _ in CLOSED_LOOP_LABELS]
    if cfg.multimodal.enabled:
        columns.append(MULTIMODAL_COLUMN)
    tables: dict = {}
    for table, spec in cfg.tables.items():
        rows = []
        for experiment, label in spec.rows:
            mine = [r for r in runs if r.table == table and r.experiment == experiment]
            cells = {c: list(mean_std([per_run.get(r.name, {}).get(c) for r in mine])) for c in columns}
            rows.append({"experiment": str(experiment), "label": str(label), "seeds": [r.seed for r in mine],
                         "cells": cells})
        tables[str(table)] = {"title": str(spec.title), "columns": columns, "rows": rows}
    return tables


def markdown_table(table: Mapping, columns: Sequence[str] | None = None) -> str:
    """One Markdown table: a row per experiment, ``mean ± std`` per column, ``n`` = seeds with results."""
    columns = list(columns or table["columns"])
    lines = ["| row | experiment | n | " + " | ".join(columns) + " |", "|---|---|---|" + "---|" * len(columns)]
    for row in table["rows"]:
        n = max((cell[2] for cell in row["cells"].values()), default=0)
        cells = [format_cell(*row["cells"][c][:2], n=row["cells"][c][2]) for c in columns]
        lines.append(f"| {row['label']} | `{row['experiment']}` | {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
