"""The `lad-train` pipeline: an ordered list of named stages, each a function of the resolved config.

`make train` runs the embedded default end to end; each stage says what it did. Stages are looked up in
``STAGES`` so an experiment can run a subset (``pipeline.stages=[train,evaluate]``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from lad_drive.errors import ConfigError

StageFn = Callable[[DictConfig, dict], dict | None]


def _write_config(cfg: DictConfig, context: dict) -> dict:
    """Write the fully resolved config next to the run (Hydra also keeps the unresolved one)."""
    run_dir = Path(cfg.paths.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / "resolved_config.yaml"
    path.write_text(OmegaConf.to_yaml(cfg, resolve=True))
    return {"resolved_config": str(path)}


STAGES: dict[str, StageFn] = {
    "config": _write_config,
}


def run_pipeline(cfg: DictConfig) -> float | None:
    names = ["config", *[s for s in cfg.pipeline.stages if s != "config"]]
    unknown = [s for s in names if s not in STAGES]
    if unknown:
        raise ConfigError(f"pipeline.stages: unknown stage(s) {unknown}; available: {sorted(STAGES)}")
    context: dict = {}
    for name in names:
        t0 = time.perf_counter()
        result = STAGES[name](cfg, context) or {}
        context.update(result)
        print(f"[lad-train] stage {name!r} done in {time.perf_counter() - t0:.1f}s: {result}")
    return context.get("objective")
