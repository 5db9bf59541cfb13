"""The study's steps as library calls: each :class:`Step` holds the call the driver makes and the CLI line that does
the same (what ``--dry-run`` prints and ``docs/results.md`` quotes), both built from one set of parameters.

Training is ``run_pipeline(compose(overrides))`` — what ``lad-train OVERRIDES`` runs —; the evaluations call
``evaluate_checkpoint`` and ``run_suite``; the crossroads data calls ``synthesize_suite`` and ``pack_dataset``.
:func:`logged` runs a step with its output (the process's stdout and stderr, those of worker processes included)
in the step's log and the process state a step may change (torch threads, RNG) restored afterwards, so each step
runs as it would alone.
"""

from __future__ import annotations

import contextlib
import os
import random
import shutil
import sys
import traceback
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig

from lad_drive.reproduce import plan as P


@dataclass(frozen=True)
class Step:
    """One step of the study. ``output`` is the file whose existence means "done" (None: always called; the step
    skips its own finished parts, as training does)."""

    what: str
    argv: list[str]
    call: Callable[[], object]
    output: Path | None
    log: Path


def _train(overrides: list[str]) -> None:
    from lad_drive.config import compose
    from lad_drive.pipeline import run_pipeline

    try:
        run_pipeline(compose(overrides))
    finally:  # the next run's WandbLogger would otherwise log into this run (one wandb run per process)
        import wandb

        if wandb.run is not None:
            wandb.finish()


def _cache_features(overrides: list[str], out: str) -> None:
    from lad_drive.config import compose
    from lad_drive.training.feature_cache import build_feature_cache

    build_feature_cache(compose(overrides), out, progress=False)


def _openloop(ckpt: Path, out: Path, max_batches: int | None) -> None:
    from lad_drive.eval.openloop import evaluate_checkpoint

    evaluate_checkpoint(str(ckpt), out_dir=out, max_batches=max_batches, progress=False)


def _closed_loop(ckpt: Path, suite: str, seed: int, out: Path, max_routes: int | None, overrides: list[str],
                 workers: int = 1) -> None:
    from lad_drive.agent.config import load_agent_config
    from lad_drive.eval.closed_loop import run_suite

    run_suite(ckpt, suite=suite, seed=seed, out_path=out, cfg={"agent": load_agent_config("default", overrides)},
              max_routes=max_routes, workers=workers, progress=False)


def _expert(suite: str, seed: int, out: Path, max_routes: int | None) -> None:
    from lad_drive.eval.expert import run_expert_suite

    run_expert_suite(suite, seed=seed, out_path=out, max_routes=max_routes, progress=False)


def _synth(routes: Path, suite: str, num_routes: int, seed: int) -> None:
    from lad_drive.sim.collect import synthesize_suite

    shutil.rmtree(routes, ignore_errors=True)  # as `lad-data synth --force`: a fresh set of routes
    synthesize_suite(routes, None, suite=suite, seed=seed, num_routes=num_routes, progress=False)


def _pack(routes: Path, shards: Path) -> None:
    from data_tools.packing import pack_dataset

    pack_dataset(routes, shards, config="embedded", overwrite=True, progress=False)


def data_step(cfg: DictConfig, study_dir: Path) -> Step:
    argv = P.data_command(cfg, study_dir)
    return Step("shared data", argv, partial(_train, argv[1:]), None, P.study_paths(study_dir)["root"] / "logs" / "data.log")


def cache_step(cfg: DictConfig, study_dir: Path) -> Step:
    out = str(P.features_dir(study_dir))
    return Step("feature cache", P.cache_command(cfg, study_dir), partial(_cache_features, P.cache_overrides(cfg, study_dir), out),
                P.features_dir(study_dir) / "manifest.json", P.study_paths(study_dir)["root"] / "logs" / "cache_features.log")


def crossroads_data_steps(cfg: DictConfig, study_dir: Path) -> tuple[list[Step], Path, Path]:
    """Synthesize and pack the crossroads family the mode-averaging analysis drives; (steps, routes, shards)."""
    data = P.study_paths(study_dir)["data"] / "crossroads"
    routes, shards = data / "routes", data / "shards"
    mm, seed = cfg.multimodal, int(cfg.data.seed)
    steps = [
        Step("crossroads synth", ["lad-data", "synth", str(routes), "--suite", str(mm.suite), "--routes",
                                  str(int(mm.num_routes)), "--seed", str(seed), "--force", "--no-progress"],
             partial(_synth, routes, str(mm.suite), int(mm.num_routes), seed), routes / "embedded_routes.json",
             data / "logs" / "crossroads_synth.log"),
        Step("crossroads pack", ["lad-data", "pack", str(routes), str(shards), "--config", "embedded", "--overwrite"],
             partial(_pack, routes, shards), shards / "manifest.json", data / "logs" / "crossroads_pack.log"),
    ]
    return steps, routes, shards


def train_step(cfg: DictConfig, study_dir: Path, run: P.StudyRun) -> Step:
    argv = P.train_command(cfg, study_dir, run)
    return Step(f"train {run.name}", argv, partial(_train, argv[1:]), None,
                P.run_dir(study_dir, run) / "logs" / "train.log")


def intent_step(cfg: DictConfig, study_dir: Path, run: P.StudyRun) -> Step:
    argv = P.intent_command(cfg, study_dir, run)
    return Step(f"intent {run.name}", argv, partial(_train, argv[1:]), P.intent_path(study_dir, run),
                P.run_dir(study_dir, run) / "logs" / "intent.log")


def openloop_step(cfg: DictConfig, study_dir: Path, run: P.StudyRun) -> Step:
    max_batches = None if cfg.openloop_max_batches is None else int(cfg.openloop_max_batches)
    out = P.openloop_path(study_dir, run)
    return Step(f"open loop {run.name}", P.openloop_command(cfg, study_dir, run),
                partial(_openloop, P.checkpoint_path(study_dir, run), out.parent, max_batches), out,
                P.run_dir(study_dir, run) / "logs" / "openloop.log")


def closed_loop_step(cfg: DictConfig, study_dir: Path, run: P.StudyRun, suite: str,
                     agent_section: Mapping | None = None) -> Step:
    out = P.closed_loop_path(study_dir, run, suite)
    max_routes = P.closed_loop_max_routes(cfg, suite)
    overrides = P.closed_loop_overrides(cfg, agent_section)
    return Step(f"closed loop {suite} {run.name}", P.closed_loop_command(cfg, study_dir, run, suite, agent_section),
                partial(_closed_loop, P.checkpoint_path(study_dir, run), suite, run.seed, out, max_routes, overrides,
                        int(cfg.closed_loop_workers)),
                out, P.run_dir(study_dir, run) / "logs" / f"closed_loop_{suite}.log")


def expert_steps(cfg: DictConfig, study_dir: Path) -> list[Step]:
    """The privileged expert on every (suite, seed) the models drive: the ceiling row of each table."""
    if not cfg.get("expert"):
        return []
    root = P.study_paths(study_dir)["root"]
    return [Step(f"expert {suite} seed {seed}", P.expert_command(cfg, study_dir, suite, seed),
                 partial(_expert, suite, int(seed), P.expert_path(study_dir, suite, seed),
                         P.closed_loop_max_routes(cfg, suite)),
                 P.expert_path(study_dir, suite, seed), root / "logs" / f"expert_{suite}_seed{seed}.log")
            for suite in P.sitting_suites(cfg) for seed in cfg.seeds]


@contextlib.contextmanager
def logged(log: Path, argv: list[str]) -> Iterator[None]:
    """Everything written to file descriptors 1 and 2 inside the block (this process's and its workers') goes to
    ``log``; torch's thread count and the torch / numpy / Python RNG states are restored on the way out."""
    log.parent.mkdir(parents=True, exist_ok=True)
    threads = torch.get_num_threads()
    rng = (torch.random.get_rng_state(), np.random.get_state(), random.getstate())
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    with log.open("w") as fh:
        fh.write(f"$ {P.shell_line(argv)}\n")
        fh.flush()
        os.dup2(fh.fileno(), 1)
        os.dup2(fh.fileno(), 2)
        try:
            yield
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
            torch.set_num_threads(threads)
            torch.random.set_rng_state(rng[0])
            np.random.set_state(rng[1])
            random.setstate(rng[2])


def run_step(step: Step) -> bool:
    """Make ``step``'s call with its output in its log; False (the traceback in the log) when it raised."""
    with logged(step.log, step.argv):
        try:
            step.call()
        except (Exception, SystemExit):  # one failed step must not stop the study; the report lists it
            traceback.print_exc()
            return False
    return True
