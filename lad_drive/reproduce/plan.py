"""What the study runs: the (table, experiment, seed) list and the exact command line of every step (the driver
makes the same steps as library calls, ``lad_drive/reproduce/steps.py``).

Pure functions of the study config and folder, so the plan can be printed (``--dry-run``), tested and copied into
``docs/results.md`` without running anything.
"""

from __future__ import annotations

import json
import shlex
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from omegaconf import DictConfig

from lad_drive.errors import ConfigError

TRAIN_STAGES = "[pretrain_encoder,stage1,stage2]"  # pretrain_encoder is up to date: it only hands over the encoder
INTENT_STAGES = "[intent]"  # the pipeline's counterfactual spread + instruction flip, on the trained run
DATA_STAGES = "[data,pretrain_encoder]"
DATA_RUN_NAME = "shared_data"


@dataclass(frozen=True)
class StudyRun:
    """One trained model of the study."""

    table: str
    experiment: str
    label: str
    seed: int
    trained_as: str = ""  # the experiment actually trained, when the row is the same model as another row

    @property
    def source(self) -> str:
        return self.trained_as or self.experiment

    @property
    def name(self) -> str:
        return f"{self.source}_s{self.seed}"


def sitting_tables(cfg: DictConfig) -> list[str]:
    """The tables this sitting runs: ``only_tables`` (null: every table of the study), in the study's order."""
    chosen = cfg.get("only_tables")
    names = [str(t) for t in cfg.tables]
    if chosen is None:
        return names
    wanted = {str(t) for t in chosen}
    if unknown := sorted(wanted - set(names)):
        raise ConfigError(f"only_tables names {unknown}, not tables of the study (it has {names})")
    return [t for t in names if t in wanted]


def plan_runs(cfg: DictConfig) -> list[StudyRun]:
    """Every (table row, seed) of this sitting's tables, table by table, row order kept. A row named in
    ``same_as`` is the same model as another row's experiment: it shares that run (trained and evaluated once)
    instead of training a copy, also when that row's own table is not run this sitting."""
    same_as = cfg.get("same_as") or {}
    return [StudyRun(table, str(row[0]), str(row[1]), int(seed), str(same_as.get(str(row[0]), "")))
            for table in sitting_tables(cfg) for row in cfg.tables[table].rows for seed in cfg.seeds]


def unique_runs(runs: list[StudyRun]) -> list[StudyRun]:
    """One run per trained model (rows that share a model via ``same_as`` appear once, as their first row)."""
    first: dict[str, StudyRun] = {}
    for run in runs:
        first.setdefault(run.name, run)
    return list(first.values())


def study_paths(study_dir: str | Path) -> dict[str, Path]:
    root = Path(study_dir)
    return {"root": root, "runs": root / "runs", "data": root / "data", "figures": root / "figures",
            "summary": root / "summary.json"}


def run_dir(study_dir: str | Path, run: StudyRun) -> Path:
    return study_paths(study_dir)["runs"] / run.name


def _shared_overrides(cfg: DictConfig, study_dir: Path) -> list[str]:
    """Pin every data seed so all runs (any seed) read the same shards, anchors and pretrained encoder."""
    p = study_paths(study_dir)
    d = int(cfg.data.seed)
    return [f"paths.output_dir={p['runs']}", f"paths.data_dir={p['data']}", f"data.generate.seed={d}",
            f"data.pack.seed={d}", f"data.anchors.seed={d}"]


def encoder_path(study_dir: str | Path) -> Path:
    """The shared perception-pretrained encoder (``pretrain.output`` of the embedded default under the study)."""
    return study_paths(study_dir)["data"] / "embedded" / "encoder" / "encoder.pt"


def features_dir(study_dir: str | Path) -> Path:
    return study_paths(study_dir)["data"] / "embedded" / "features"


def cache_overrides(cfg: DictConfig, study_dir: str | Path) -> list[str]:
    """The training-config overrides whose frozen shared encoder ``lad-data cache-features`` runs once for every run."""
    study_dir = Path(study_dir)
    return [f"experiment={cfg.data.experiment}", *_shared_overrides(cfg, study_dir),
            *[str(o) for o in cfg.data.overrides], f"model.vision_encoder.checkpoint={encoder_path(study_dir)}"]


def cache_command(cfg: DictConfig, study_dir: str | Path) -> list[str]:
    """``lad-data cache-features`` argv: the frozen shared encoder's tokens, computed once for every run."""
    return ["lad-data", "cache-features", str(features_dir(study_dir)), *cache_overrides(cfg, study_dir),
            "--no-progress"]


def data_command(cfg: DictConfig, study_dir: str | Path) -> list[str]:
    """``lad-train`` argv that builds the shared dataset (routes, shards, anchors) and pretrains the encoder."""
    study_dir = Path(study_dir)
    return ["lad-train", f"experiment={cfg.data.experiment}", f"seed={int(cfg.data.seed)}",
            f"run_name={DATA_RUN_NAME}", f"pipeline.stages={DATA_STAGES}", *_shared_overrides(cfg, study_dir),
            *[str(o) for o in cfg.data.overrides]]


def train_command(cfg: DictConfig, study_dir: str | Path, run: StudyRun) -> list[str]:
    """``lad-train`` argv of one (experiment, seed): the study-wide overrides, then the row's own."""
    study_dir = Path(study_dir)
    rows = cfg.get("row_overrides") or {}
    return ["lad-train", *merge_overrides([
        f"experiment={run.source}", f"seed={run.seed}", f"run_name={run.name}",
        f"pipeline.stages={TRAIN_STAGES}", *_shared_overrides(cfg, study_dir),
        *([f"data.features_dir={features_dir(study_dir)}"] if cfg.get("feature_cache") else []),
        *[str(o) for o in cfg.data.overrides], *[str(o) for o in cfg.train_overrides],
        *[str(o) for o in rows.get(run.source, [])]])]


def intent_command(cfg: DictConfig, study_dir: str | Path, run: StudyRun) -> list[str]:
    """``lad-train`` argv of the run's ``intent`` stage alone (its own step: a failure there costs no other cell)."""
    return [f"pipeline.stages={INTENT_STAGES}" if a.startswith("pipeline.stages=") else a
            for a in train_command(cfg, study_dir, run)]


def merge_overrides(overrides: list[str]) -> list[str]:
    """Keep one ``key=value`` per key, the last one winning (Hydra refuses a key given twice)."""
    merged: dict[str, str] = {}
    for item in overrides:
        key = item.split("=", 1)[0]
        merged.pop(key, None)
        merged[key] = item
    return list(merged.values())


def checkpoint_path(study_dir: str | Path, run: StudyRun) -> Path:
    return run_dir(study_dir, run) / "checkpoints" / "last.ckpt"


def openloop_path(study_dir: str | Path, run: StudyRun) -> Path:
    return run_dir(study_dir, run) / "eval" / "openloop" / "openloop.json"


def closed_loop_path(study_dir: str | Path, run: StudyRun, suite: str) -> Path:
    return run_dir(study_dir, run) / "eval" / "closed_loop" / f"{suite}_seed{run.seed}.json"


def multimodal_path(study_dir: str | Path, run: StudyRun) -> Path:
    return run_dir(study_dir, run) / "eval" / "multimodal.json"


def openloop_command(cfg: DictConfig, study_dir: str | Path, run: StudyRun) -> list[str]:
    argv = ["lad-eval", "openloop", "--ckpt", str(checkpoint_path(study_dir, run)),
            "--out", str(openloop_path(study_dir, run).parent), "--no-progress"]
    if cfg.openloop_max_batches is not None:
        argv += ["--max-batches", str(int(cfg.openloop_max_batches))]
    return argv


def agent_overrides(agent_section: Mapping | None) -> list[str]:
    """A run's ``agent`` config (what its experiment changed) as ``KEY=VALUE`` overrides for lad-eval closed-loop."""
    if not agent_section:
        return []
    flat: list[str] = []

    def walk(prefix: str, node) -> None:
        if isinstance(node, Mapping):
            for key, value in node.items():
                walk(f"{prefix}.{key}" if prefix else str(key), value)
        else:
            value = json.dumps(list(node)) if isinstance(node, (list, tuple)) else \
                ("null" if node is None else str(node))
            flat.append(f"{prefix}={value}")

    walk("", agent_section)
    return flat


def suites_for(cfg: DictConfig, table: str) -> list[str]:
    """The closed-loop suites a table's rows drive: ``suites``, or the subset ``table_suites`` names for it."""
    chosen = (cfg.get("table_suites") or {}).get(table)
    return [str(s) for s in cfg.suites if chosen is None or str(s) in {str(c) for c in chosen}]


def sitting_suites(cfg: DictConfig) -> list[str]:
    """The suites some table of this sitting drives (the expert drives only these)."""
    used = {s for t in sitting_tables(cfg) for s in suites_for(cfg, t)}
    return [str(s) for s in cfg.suites if str(s) in used]


def intent_path(study_dir: str | Path, run: StudyRun) -> Path:
    """The run's counterfactual spread + instruction-flip file (the pipeline's ``intent`` stage)."""
    return run_dir(study_dir, run) / "eval" / "intent.json"


def expert_path(study_dir: str | Path, suite: str, seed: int) -> Path:
    """The privileged expert's results on ``suite`` seeded as the runs of ``seed`` (the same routes)."""
    return study_paths(study_dir)["root"] / "expert" / f"{suite}_seed{int(seed)}.json"


def expert_command(cfg: DictConfig, study_dir: str | Path, suite: str, seed: int) -> list[str]:
    """The expert on the routes every model of ``seed`` drives on ``suite`` (``lad-train``'s expert stage does
    the same for one run)."""
    argv = ["lad-eval", "expert", "--suite", suite, "--seed", str(int(seed)),
            "--out", str(expert_path(study_dir, suite, seed))]
    max_routes = closed_loop_max_routes(cfg, suite)
    return argv + (["--max-routes", str(max_routes)] if max_routes is not None else [])


def closed_loop_max_routes(cfg: DictConfig, suite: str) -> int | None:
    """How many routes of ``suite`` the study drives (None: every route)."""
    max_routes = (cfg.get("closed_loop_routes") or {}).get(suite)
    return None if max_routes is None else int(max_routes)


def closed_loop_overrides(cfg: DictConfig, agent_section: Mapping | None = None) -> list[str]:
    """Agent overrides of a run's closed loop: its experiment's ``agent`` settings, then the study's tick cap."""
    cap = cfg.get("closed_loop_max_ticks")
    return agent_overrides(agent_section) + ([f"closed_loop.max_ticks={int(cap)}"] if cap is not None else [])


def closed_loop_command(cfg: DictConfig, study_dir: str | Path, run: StudyRun, suite: str,
                        agent_section: Mapping | None = None) -> list[str]:
    argv = ["lad-eval", "closed-loop", "--ckpt", str(checkpoint_path(study_dir, run)), "--suite", suite,
            "--seed", str(run.seed), "--out", str(closed_loop_path(study_dir, run, suite))]
    max_routes = closed_loop_max_routes(cfg, suite)
    if max_routes is not None:
        argv += ["--max-routes", str(max_routes)]
    if int(cfg.closed_loop_workers) > 1:
        argv += ["--workers", str(int(cfg.closed_loop_workers))]
    return argv + closed_loop_overrides(cfg, agent_section)  # last: the study's cap wins


def shell_line(argv: list[str]) -> str:
    return " ".join(shlex.quote(a) for a in argv)


def multirun_command(cfg: DictConfig) -> str:
    """The equivalent Hydra multirun of the training part (one sweep over every row and seed)."""
    experiments = ",".join(dict.fromkeys(str(row[0]) for t in sitting_tables(cfg) for row in cfg.tables[t].rows))
    seeds = ",".join(str(int(s)) for s in cfg.seeds)
    d = int(cfg.data.seed)
    return (f"lad-train -m experiment={experiments} seed={seeds} 'run_name=${{experiment_name}}_s${{seed}}' "
            f"'pipeline.stages=[data,pretrain_encoder,stage1,stage2,openloop,intent,closed_loop,expert,summary]' "
            f"data.generate.seed={d} data.pack.seed={d} data.anchors.seed={d}")
