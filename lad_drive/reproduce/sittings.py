"""A study in several sittings: a sitting runs some tables (``only_tables``) and keeps the others from an earlier
sitting's summary (``previous_summary``), each table labelled with the sitting (commit, machine, time) that
produced it — the full study is ~3.3 h on 2 cores, and a lost study folder should not cost the tables already run.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

from omegaconf import DictConfig

from lad_drive.errors import ConfigError
from lad_drive.reproduce.plan import sitting_tables

NOT_RUN_PREFIX = "not run yet"


def previous_summary(cfg: DictConfig, repo_root: Path) -> dict | None:
    """The earlier sitting's summary named by ``previous_summary`` (relative to the repository root), or None."""
    name = cfg.get("previous_summary")
    if not name:
        return None
    path = Path(str(name))
    path = path if path.is_absolute() else repo_root / path
    if not path.is_file():
        raise ConfigError(f"previous_summary {path} does not exist (the summary.json of an earlier sitting)")
    try:
        summary = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ConfigError(f"previous_summary {path} is not a study summary: {exc}") from exc
    if not isinstance(summary, dict) or not isinstance(summary.get("tables"), dict):
        raise ConfigError(f"previous_summary {path} has no 'tables': not a study summary")
    return summary


def provenance(meta: Mapping) -> dict:
    """What identifies a sitting: commit, machine, when it finished and how long it ran."""
    return {key: meta.get(key) for key in ("commit", "machine", "finished", "wall_minutes")}


def runs_every_table(cfg: DictConfig) -> bool:
    return len(sitting_tables(cfg)) == len(cfg.tables)


def merge_sittings(cfg: DictConfig, summary: Mapping, previous: Mapping | None) -> dict:
    """The study's summary: this sitting's tables, then (in the study's table order) each table it did not run
    taken from ``previous`` with that sitting's provenance; the earlier runs' metrics and failed steps carried
    along (its "not run yet" line is this sitting's business now). Without ``previous``: ``summary`` itself, its
    tables labelled with this sitting."""
    mine = provenance(summary["meta"])
    tables = {name: {**table, "provenance": mine} for name, table in summary["tables"].items()}
    if previous is None:
        return {**summary, "tables": tables}
    earlier = provenance(previous.get("meta", {}))
    merged: dict = {}
    for name in (str(t) for t in cfg.tables):
        if name in tables:
            merged[name] = tables[name]
        elif name in previous["tables"]:
            kept = dict(previous["tables"][name])
            kept.setdefault("provenance", earlier)
            merged[name] = kept
    carried = [f for f in previous.get("failures", []) if not f.startswith(NOT_RUN_PREFIX)]
    per_run = {**previous.get("per_run", {}), **summary["per_run"]}
    return {**summary, "tables": merged, "per_run": per_run,
            "failures": list(summary["failures"]) + [f"(earlier sitting) {f}" if not f.startswith("(earlier")
                                                     else f for f in carried],
            "kept_tables": sorted(set(merged) - set(tables))}


def kept_figures(previous: Mapping | None, figures_dir: Path) -> dict[str, str]:
    """The earlier sitting's figures that are still in ``figures_dir`` (a sitting of some tables does not redraw
    the study-wide figures: they would show only its rows)."""
    if previous is None:
        return {}
    out = {}
    for name, path in (previous.get("figures") or {}).items():
        here = figures_dir / Path(str(path)).name
        if here.is_file():
            out[name] = str(here)
    return out
