"""Run the study: shared data once, then train → open loop → closed loop → crossroads per (experiment, seed).

A sweep of library calls (``lad_drive/reproduce/steps.py``: the pipeline's ``run_pipeline`` for training,
``evaluate_checkpoint``, ``run_suite``, ...) over the planned runs, then the aggregator: each step's output goes
to its log in ``<run>/logs/`` (which starts with the equivalent CLI line); an evaluation whose output exists is
skipped and training skips its finished stages, so an interrupted study resumes where it stopped. A failed step is
recorded and the study goes on (its cells stay empty and the report lists it).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf
from rich.console import Console
from rich.progress import Progress

from lad_drive.constants import LATERAL_ACTION_INDEX
from lad_drive.reproduce import plan as P
from lad_drive.reproduce import steps as S
from lad_drive.reproduce.aggregate import aggregate, run_metrics
from lad_drive.reproduce.report import machine_info, now_utc, render_block, write_results_doc
from lad_drive.reproduce.sittings import kept_figures, merge_sittings, previous_summary, runs_every_table
from lad_drive.training.tracking import git_revision

REPO_ROOT = Path(__file__).resolve().parents[2]
STEP_ENVIRONMENT = {"SDL_VIDEODRIVER": "offscreen", "WANDB_MODE": "offline", "WANDB_SILENT": "true"}


def _terminal_console() -> Console:
    """A console on a copy of the terminal's stdout, so the study's progress bar stays on the terminal while a
    step's own output is redirected into its log."""
    try:
        return Console(file=os.fdopen(os.dup(sys.stdout.fileno()), "w", buffering=1))
    except (AttributeError, OSError, ValueError):  # no real stdout (e.g. captured by a test runner)
        return Console()


def study_dir_for(cfg: DictConfig) -> Path:
    root = Path(os.environ.get("LAD_OUTPUT_DIR", REPO_ROOT / "outputs"))
    return root / str(cfg.output_subdir)


def _agent_section(study_dir: Path, run: P.StudyRun) -> dict | None:
    """What the run's experiment sets in ``agent`` (e.g. the baseline's PID gains). The frame window needs no
    override: the agent defaults to the checkpoint's training window (``buffer.max_frames: null``)."""
    resolved = P.run_dir(study_dir, run) / "resolved_config.yaml"
    if not resolved.is_file():
        return None
    section = OmegaConf.load(resolved).get("agent")  # null where the experiment leaves conf/agent as it is
    return (OmegaConf.to_container(section, resolve=False) or None) if section is not None else None


def run_study(cfg: DictConfig, study_dir: Path | None = None, dry_run: bool = False,
              console: Console | None = None, report_only: bool = False) -> dict:
    """Execute (or, with ``dry_run``, only print) the whole study; returns the summary it writes.

    ``report_only`` runs no step: it aggregates what the study folder already holds (a study finished in several
    sittings reports its finished runs; the others' cells stay empty and the report lists them as not run).
    ``only_tables`` runs some tables, ``previous_summary`` keeps the others from an earlier sitting
    (``lad_drive/reproduce/sittings.py``)."""
    console = console or _terminal_console()
    study_dir = Path(study_dir or study_dir_for(cfg))
    previous = previous_summary(cfg, REPO_ROOT)  # the tables this sitting does not run (``only_tables``)
    rows = P.plan_runs(cfg)
    runs = P.unique_runs(rows)  # what is trained; `rows` is what the tables show
    suites = [str(s) for s in cfg.suites]
    mm_steps, mm_routes, mm_shards = S.crossroads_data_steps(cfg, study_dir)
    shared = [S.data_step(cfg, study_dir)] + ([S.cache_step(cfg, study_dir)] if cfg.feature_cache else [])
    shared += S.expert_steps(cfg, study_dir)
    if dry_run:
        commands = [step.argv for step in shared] + ([step.argv for step in mm_steps] if cfg.multimodal.enabled else [])
        for run in runs:
            commands += [P.train_command(cfg, study_dir, run), P.openloop_command(cfg, study_dir, run),
                         P.intent_command(cfg, study_dir, run)]
            commands += [P.closed_loop_command(cfg, study_dir, run, suite) for suite in P.suites_for(cfg, run.table)]
        lines = [P.shell_line(c) for c in commands]
        print("\n".join(lines))
        return {"runs": [r.name for r in runs], "dry_run": True, "commands": lines}

    for key, value in STEP_ENVIRONMENT.items():
        os.environ.setdefault(key, value)
    t0 = time.perf_counter()
    # A run without its checkpoint has not been trained (report_only: its steps are not run, only listed).
    unfinished = {f"train {run.name}" for run in runs if not P.checkpoint_path(study_dir, run).is_file()}
    # before the study rewrites results.md and its figures (tracked files)
    commit = git_revision(REPO_ROOT, mark_dirty=True) or "unknown"
    failures: list[str] = []
    per_run: dict[str, dict] = {}
    total = len(shared) + (len(mm_steps) if cfg.multimodal.enabled else 0) + \
        sum(4 + len(P.suites_for(cfg, run.table)) for run in runs)
    with Progress(console=console) as progress:
        task = progress.add_task("reproduction study", total=total)

        def step(item: S.Step) -> bool:
            progress.update(task, description=item.what)
            ok = True
            if report_only:
                done = item.output.exists() if item.output is not None else item.what not in unfinished
                progress.advance(task)
                return done
            if item.output is None or not item.output.exists():
                ok = S.run_step(item)
                if not ok:
                    failures.append(f"{item.what} (log: `{item.log}`)")
            progress.advance(task)
            return ok

        for item in shared:
            step(item)
        mm_ready = cfg.multimodal.enabled and all(step(item) for item in mm_steps)
        for run in runs:
            # Always called: training itself skips finished stages and resumes a run interrupted mid-training.
            trained = step(S.train_step(cfg, study_dir, run))
            run_suites = P.suites_for(cfg, run.table)
            if trained:
                step(S.openloop_step(cfg, study_dir, run))
                step(S.intent_step(cfg, study_dir, run))
                for suite in run_suites:
                    step(S.closed_loop_step(cfg, study_dir, run, suite, _agent_section(study_dir, run)))
            else:
                progress.advance(task, 2 + len(run_suites))
            progress.update(task, description=f"crossroads {run.name}")
            if trained and mm_ready and not report_only and not P.multimodal_path(study_dir, run).exists():
                _crossroads(cfg, study_dir, run, mm_shards, mm_routes, failures)
            progress.advance(task)
            per_run[run.name] = run_metrics(study_dir, run, suites)
    tables = aggregate(cfg, rows, per_run, study_dir)
    figures: dict[str, str] = {}
    if runs_every_table(cfg) or previous is None:
        for name, make in (("study figures", lambda: study_figures(cfg, study_dir, runs, per_run)),
                           ("counterfactual panel", lambda: _counterfactual_figure(
                               cfg, study_dir, runs, mm_shards if cfg.multimodal.enabled else None))):
            try:
                figures.update(make())
            except Exception as exc:  # a figure must not cost the tables; the report lists it
                failures.append(f"{name}: {type(exc).__name__}: {exc}")
    else:
        figures = kept_figures(previous, REPO_ROOT / str(cfg.figures_subdir))
    meta = {"study": str(cfg.name), "seeds": list(cfg.seeds), "suites": suites, "command": str(cfg.command),
            "commit": commit, "machine": machine_info(), "finished": now_utc(),
            "wall_minutes": None if report_only else (time.perf_counter() - t0) / 60.0}
    if report_only and unfinished:
        failures.append(f"not run yet (report of the finished steps only): {', '.join(sorted(unfinished))}")
    paths = P.study_paths(study_dir)
    summary = merge_sittings(cfg, {"meta": meta, "tables": tables, "per_run": per_run, "failures": failures,
                                   "figures": figures}, previous)
    paths["summary"].parent.mkdir(parents=True, exist_ok=True)
    paths["summary"].write_text(json.dumps(summary, indent=1, allow_nan=True))
    doc = REPO_ROOT / str(cfg.results_doc)
    doc_figures = {name: os.path.relpath(path, doc.parent) for name, path in figures.items()}
    write_results_doc(doc, render_block(summary["tables"], meta, doc_figures, summary["failures"]))
    console.print(f"[reproduce] {len(runs)} runs, {len(failures)} failed step(s); tables in {doc}; "
                  f"summary {paths['summary']}")
    return summary


def shard_files(shards_dir: Path) -> list[str]:
    """Every clip shard (train and val) of a packed folder: the crossroads analysis reads all of them."""
    return sorted(str(p) for p in Path(shards_dir).glob("*.tar"))


def _crossroads(cfg: DictConfig, study_dir: Path, run: P.StudyRun, shards: Path, routes: Path,
                failures: list) -> None:
    from lad_drive.reproduce.multimodal import evaluate_crossroads

    try:
        evaluate_crossroads(P.checkpoint_path(study_dir, run), shard_files(shards), routes, cfg.multimodal,
                            P.multimodal_path(study_dir, run), seed=run.seed)
    except Exception as exc:  # one bad run must not stop the study; the report lists it
        failures.append(f"crossroads {run.name}: {type(exc).__name__}: {exc}")


def study_figures(cfg: DictConfig, study_dir: Path, runs: list[P.StudyRun], per_run: dict) -> dict[str, str]:
    """Write the study figures into ``figures_subdir`` (next to results.md); ``{name: path}`` of those made."""
    from lad_drive.eval.plots import save_figure
    from lad_drive.reproduce.figures import plot_calibration_grid, plot_mode_outcomes

    out = REPO_ROOT / str(cfg.figures_subdir)
    made: dict[str, str] = {}
    anchors_png = P.study_paths(study_dir)["data"] / "embedded" / "anchors" / "anchors.png"
    if anchors_png.is_file():
        out.mkdir(parents=True, exist_ok=True)
        made["anchors (paper Fig. 3 style)"] = str(shutil.copy(anchors_png, out / "anchors.png"))
    first = {}
    for run in runs:
        first.setdefault((run.table, run.experiment), run)
    reliabilities, outcomes = {}, {}
    for (_, experiment), run in first.items():
        ol = P.openloop_path(study_dir, run)
        if ol.is_file():
            m = json.loads(ol.read_text())["metrics"]
            reliabilities[experiment] = (m["reliability"], m["ece"])
            panel = ol.parent / "panel_0.png"
            if panel.is_file() and experiment == "table3_lat_ego":
                out.mkdir(parents=True, exist_ok=True)
                made["qualitative panel (paper Fig. 4 style)"] = str(shutil.copy(panel, out / "qualitative.png"))
        mm = P.multimodal_path(study_dir, run)
        if mm.is_file():
            outcomes[experiment] = json.loads(mm.read_text())["rates"]
    if reliabilities:
        made["calibration of p̂ (first seed per row)"] = str(save_figure(plot_calibration_grid(reliabilities),
                                                                         out / "calibration.png"))
    if outcomes:
        made["crossroads outcomes (mode averaging)"] = str(save_figure(plot_mode_outcomes(outcomes),
                                                                        out / "mode_averaging.png"))
    return made


def _counterfactual_scene(clips, cf_cfg) -> tuple[dict, int] | None:
    """The first (clip, frame) whose expert lateral action is one of ``prefer_actions`` (a turn, where intent
    matters: on the shared approach of a crossroads scene every instruction looks the same); else the first clip
    at ``frame``."""
    wanted = {LATERAL_ACTION_INDEX[str(a)] for a in cf_cfg.prefer_actions}
    first = None
    for clip in clips:
        first = first or clip
        labels = np.asarray(clip.get("lateral_action", []))
        hits = np.flatnonzero(np.isin(labels, list(wanted)))
        if hits.size:
            return clip, int(hits[0])
    return (first, int(cf_cfg.frame)) if first is not None else None


def _counterfactual_figure(cfg: DictConfig, study_dir: Path, runs: list[P.StudyRun], shards: Path | None
                           ) -> dict[str, str]:
    """The LAD-Drive row's first checkpoint on a crossroads turn, p̂ forced to each one-hot action."""
    from lad_drive.data.collate import collate_clips
    from lad_drive.data.features import ClipFeatureBuilder
    from lad_drive.data.reader import read_clips
    from lad_drive.eval.plots import save_figure
    from lad_drive.reproduce.counterfactual import counterfactual_predictions, endpoint_spread
    from lad_drive.reproduce.figures import plot_counterfactual_panel
    from lad_drive.training.checkpoint import load_system

    run = next((r for r in runs if r.experiment == str(cfg.counterfactual.experiment)), None)
    if run is None or shards is None or not P.checkpoint_path(study_dir, run).is_file():
        return {}
    system = load_system(P.checkpoint_path(study_dir, run))
    builder = ClipFeatureBuilder(system.hparams["run_config"]["data"]["features"], system.tokenizer)
    picked = _counterfactual_scene(read_clips(shard_files(shards)), cfg.counterfactual) if shard_files(shards) \
        else None
    if picked is None:
        return {}
    clip, frame = picked
    batch = collate_clips([builder.sample(clip)], builder.pad_token_id)
    own = system.model.predict(batch["features"], generator=None)["action_probs"][0, frame].numpy()
    forced = counterfactual_predictions(system.model, batch["features"], seed=run.seed)
    trajectories = {a: p["trajectory"][0, frame].numpy() for a, p in forced.items()}
    spread = endpoint_spread(trajectories)
    fig = plot_counterfactual_panel(trajectories, own, batch["targets"]["waypoints"][0, frame].numpy(),
                                    clip["instruction"],
                                    title=f"counterfactual intent ({run.name}; endpoint spread {spread:.2f} m)")
    path = save_figure(fig, REPO_ROOT / str(cfg.figures_subdir) / "counterfactual.png")
    return {"counterfactual intent (p̂ := one-hot)": str(path)}
