"""Load a study config from ``conf/reproduce/`` (``quick`` is a delta merged over ``default``)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from omegaconf import DictConfig, ListConfig

from lad_drive.config import CONF_DIR, load_group
from lad_drive.errors import ConfigError

BASE_NAME = "default"


def load_study_config(name_or_path: str | Path = BASE_NAME, overrides: Sequence[str] | None = None) -> DictConfig:
    """``conf/reproduce/default.yaml``, merged with ``<name>.yaml`` (unless it is the default) and dotlist overrides.

    Lists (table rows, seeds, suites, overrides) are replaced, not concatenated, so a variant states them whole.
    Everything is merged onto the typed schema (lad_drive/schemas/reproduce.py): a misspelt key or a wrong type is a
    ConfigError naming the key.
    """
    cfg = load_group("reproduce", name_or_path, overrides, base=BASE_NAME, what="study")
    validate_study_config(cfg)
    return cfg


def validate_study_config(cfg: DictConfig) -> None:
    """One-line errors for the mistakes a user can make in a study file."""
    known = {p.stem for p in (CONF_DIR / "experiment").glob("*.yaml")}
    for table, spec in cfg.tables.items():
        if not isinstance(spec.rows, ListConfig) or not spec.rows:
            raise ConfigError(f"tables.{table}.rows must be a non-empty list of [experiment, label]")
        for row in spec.rows:
            if len(row) != 2:
                raise ConfigError(f"tables.{table}.rows: {list(row)} is not [experiment, label]")
            if row[0] not in known:
                raise ConfigError(f"tables.{table}.rows: experiment {row[0]!r} is not in conf/experiment/")
    if not cfg.seeds:
        raise ConfigError("seeds must list at least one seed")
    if cfg.multimodal.enabled and int(cfg.multimodal.num_routes) % 3:
        raise ConfigError(f"multimodal.num_routes must be a multiple of 3 (triplets), got {cfg.multimodal.num_routes}")
