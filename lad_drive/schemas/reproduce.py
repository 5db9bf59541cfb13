"""The typed shape of a study config (``conf/reproduce/``): every key with its type, no values.

``conf/reproduce/default.yaml`` gives the values and a variant (``quick``, ``langauto``) or a user's file changes
some; :func:`lad_drive.reproduce.config.load_study_config` merges them onto this schema, so a misspelt key or a
value of the wrong type fails at load time, naming the key, before an hour of study has run.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from omegaconf import MISSING


@dataclass
class Table:
    title: str = MISSING
    rows: list[Any] = MISSING  # [experiment name (conf/experiment/), row label] pairs


@dataclass
class StudyData:
    experiment: str = MISSING  # whose data + pretrain_encoder stages build the shared shards, anchors and encoder
    seed: int = MISSING
    overrides: list[str] = MISSING


@dataclass
class Multimodal:
    enabled: bool = MISSING
    suite: str = MISSING
    num_routes: int = MISSING
    far_m: float = MISSING
    hull_tolerance_m: float = MISSING
    min_mode_separation_m: float = MISSING
    frame_tolerance: int = MISSING
    route_id_pattern: str = MISSING
    max_scenes: int | None = MISSING


@dataclass
class Counterfactual:
    experiment: str = MISSING
    prefer_actions: list[str] = MISSING
    frame: int = MISSING


@dataclass
class StudyConfig:
    name: str = MISSING
    tables: dict[str, Table] = MISSING
    same_as: dict[str, str] = field(default_factory=dict)
    seeds: list[int] = MISSING
    suites: list[str] = MISSING
    closed_loop_routes: dict[str, int | None] = field(default_factory=dict)
    table_suites: dict[str, list[str]] = field(default_factory=dict)  # a table's rows drive only these suites
    closed_loop_max_ticks: int | None = MISSING
    closed_loop_workers: int = 1  # routes driven in parallel processes (the same results for any count)
    expert: bool = True  # the privileged expert on every (suite, seed): each table's ceiling row
    paired_reference: str = ""  # the row every other row is compared with, route by route ("": none)
    only_tables: list[str] | None = None  # this sitting runs only these tables (None: every table)
    previous_summary: str | None = None  # a summary.json whose tables this sitting does not run are kept
    openloop_max_batches: int | None = MISSING
    data: StudyData = field(default_factory=StudyData)
    feature_cache: bool = MISSING
    train_overrides: list[str] = MISSING
    row_overrides: dict[str, list[str]] = field(default_factory=dict)
    multimodal: Multimodal = field(default_factory=Multimodal)
    counterfactual: Counterfactual = field(default_factory=Counterfactual)
    output_subdir: str = MISSING
    results_doc: str = MISSING
    figures_subdir: str = MISSING
    calibration_bins: int = MISSING
    command: str = MISSING
