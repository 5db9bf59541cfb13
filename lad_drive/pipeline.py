"""The `lad-train` pipeline: an ordered list of named stages, each a function of the resolved config.

`make train` runs the embedded default end to end (``conf/experiment/tiny.yaml``)::

    data → pretrain_encoder → stage1 → stage2 → openloop → closed_loop → summary

(``experiment=smol`` starts with ``llm_weights``: the pretrained LLM folder, fetched and converted on first use.)

Each stage says what it did and returns a dict merged into the shared context. Stages are looked up in
``STAGES`` so an experiment can run a subset (``pipeline.stages=[train,openloop]``; `make data` runs ``[data]``).
With ``pipeline.skip_up_to_date`` a stage whose outputs exist and are newer than its inputs is skipped, so a
re-run of `make train` only redoes what changed.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path

from omegaconf import DictConfig, OmegaConf, open_dict

from lad_drive.errors import CommandError, ConfigError

StageFn = Callable[[DictConfig, dict], dict | None]
# Training metrics shown per stage and in the summary (all of them are in the CSV / wandb run).
SUMMARY_METRICS = ("train/loss_epoch", "val/loss", "val/ade", "val/fde", "val/min_ade", "val/action_accuracy",
                   "val/action_macro_recall", "val/ece")


def _console():
    from rich.console import Console

    return Console(stderr=False, highlight=False)


def _up_to_date(outputs: list[Path], inputs: list[Path]) -> bool:
    """All outputs exist and none is older than the newest existing input."""
    if not outputs or not all(p.exists() for p in outputs):
        return False
    newest_input = max((p.stat().st_mtime for p in inputs if p.exists()), default=0.0)
    return min(p.stat().st_mtime for p in outputs) >= newest_input


def _skip(cfg: DictConfig) -> bool:
    return bool(cfg.pipeline.get("skip_up_to_date", True))


def _write_config(cfg: DictConfig, context: dict) -> dict:
    """Write the fully resolved config next to the run (Hydra also keeps the unresolved one)."""
    run_dir = Path(cfg.paths.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / "resolved_config.yaml"
    path.write_text(OmegaConf.to_yaml(cfg, resolve=True))
    return {"resolved_config": str(path), "run_dir": str(run_dir)}


# --- data ------------------------------------------------------------------------------------------------


def _lad_data(argv: list[str]) -> None:
    """Run a `lad-data` subcommand in-process; a non-zero exit becomes a one-line CommandError."""
    from data_tools.cli import main as lad_data

    code = lad_data([str(a) for a in argv])
    if code != 0:
        raise CommandError(f"`lad-data {' '.join(map(str, argv))}` failed with exit code {code}")


def _has_routes(folder: Path) -> bool:
    return folder.is_dir() and any(p.name.startswith("routes_") for p in folder.iterdir())


def _generate_routes(cfg: DictConfig) -> str:
    data = cfg.data
    source_dir = Path(str(data.source_dir))
    if data.source == "lmdrive":
        if not _has_routes(source_dir) and not any(source_dir.glob("*.tar.zst")):
            raise ConfigError(f"data.source_dir {source_dir} holds no LMDrive routes: set LAD_DATASET_ROOT")
        return "user dataset"
    if _skip(cfg) and _has_routes(source_dir):
        return "routes up to date"
    gen = data.generate
    if data.source == "synth":
        argv = ["synth", source_dir, "--routes", gen.num_routes, "--seed", gen.seed, "--workers", gen.workers,
                "--force"]
        if gen.get("synth_suite"):
            argv += ["--suite", gen.synth_suite]
        overrides = gen.get("synth_set")
        overrides = OmegaConf.to_container(overrides, resolve=True) if overrides is not None else {}
        for key, value in _dotted(overrides).items():
            argv += ["--set", f"{key}={value}"]
        _lad_data(argv)
    elif data.source == "testgen":
        w, h = gen.testgen_image_size
        _lad_data(["testgen", source_dir, "--routes", gen.num_routes, "--seed", gen.seed,
                   "--image-size", f"{w}x{h}", "--lidar-points", gen.testgen_lidar_points])
    else:
        raise ConfigError(f"data.source must be synth, testgen or lmdrive, got {data.source!r}")
    return f"{gen.num_routes} routes ({data.source})"


def _stage_data(cfg: DictConfig, context: dict) -> dict:
    """Generate (synth / testgen) → pack into clip shards → fit k-means anchors."""
    from lad_drive.training.fit import anchor_paths

    data = cfg.data
    shards_dir = Path(str(data.shards_dir))
    manifest = shards_dir / "manifest.json"
    anchors_npy, anchor_stats = anchor_paths(data)
    routes = _generate_routes(cfg)
    source_dir = Path(str(data.source_dir))
    if _skip(cfg) and _up_to_date([manifest], [source_dir]):
        packed = "shards up to date"
    else:
        pack = data.pack
        _lad_data(["pack", source_dir, shards_dir, "--config", pack.config, "--workers", pack.workers,
                   "--seed", pack.seed, "--overwrite"])
        packed = "packed"
    if _skip(cfg) and _up_to_date([anchors_npy, anchor_stats], [manifest]):
        anchors = "anchors up to date"
    else:
        _lad_data(["anchors", shards_dir, "--out", anchors_npy.parent, "--k", data.anchors.k,
                   "--seed", data.anchors.seed])
        anchors = f"k={data.anchors.k}"
    return {"data": f"{routes}; {packed}; {anchors}", "shards_dir": str(shards_dir)}


# --- LLM weights --------------------------------------------------------------------------------------------


def _stage_llm_weights(cfg: DictConfig, context: dict) -> dict:
    """Write the pretrained LLM folder with ``model.llm.fetch`` (a `lad-data` subcommand, e.g. ``smol-llm``) when
    the model needs one; the subcommand itself is a no-op when the folder is up to date."""
    llm = cfg.model.llm
    if llm.source != "pretrained" or not llm.get("fetch"):
        return {"llm_weights": "nothing to fetch (model.llm.fetch unset)"}
    if not llm.path:
        raise ConfigError(f"model.llm.fetch is {llm.fetch!r} but model.llm.path is unset: set model.llm.path")
    _lad_data([str(llm.fetch), "--out", str(llm.path)])
    return {"llm_weights": str(llm.path)}


# --- encoder pretraining and training ----------------------------------------------------------------------


def _stage_pretrain_encoder(cfg: DictConfig, context: dict) -> dict:
    """Perception pretraining of the small vision encoder; later stages load (and freeze) it."""
    from lad_drive.training.pretrain_encoder import encoder_matches_recipe, pretrain_encoder, pretrained_encoder_path

    out = pretrained_encoder_path(cfg)
    manifest = Path(str(cfg.data.shards_dir)) / "manifest.json"
    if _skip(cfg) and _up_to_date([out], [manifest]) and encoder_matches_recipe(out, cfg):
        return {"encoder_checkpoint": str(out), "pretrain": "up to date"}
    result = pretrain_encoder(cfg)
    return {"encoder_checkpoint": result["checkpoint"], "pretrain": result["metrics"]}


def _stage_cache_features(cfg: DictConfig, context: dict) -> dict:
    """Encode every clip once with the frozen encoder (``lad-data cache-features``): training then reads encoder
    tokens instead of decoding cameras and LiDAR and running the encoder at every step."""
    from lad_drive.training.feature_cache import build_feature_cache

    out = Path(str(cfg.pipeline.feature_cache_dir))
    manifest = out / "manifest.json"
    inputs = [Path(str(cfg.data.shards_dir)) / "manifest.json"]
    if context.get("encoder_checkpoint"):
        inputs.append(Path(context["encoder_checkpoint"]))
    if _skip(cfg) and _up_to_date([manifest], inputs) and _cache_matches_augmentation(manifest, cfg):
        return {"features_dir": str(out), "feature_cache": "up to date"}
    build_feature_cache(_with_encoder(cfg, {k: v for k, v in context.items() if k != "features_dir"}), out)
    return {"features_dir": str(out), "feature_cache": str(out)}


def _cache_matches_augmentation(manifest: Path, cfg: DictConfig) -> bool:
    """False when mirror augmentation is on but the cache was built without the mirrored tokens, or when its
    yaw-rotated tokens are not those of ``data.features.augment.yaw``."""
    from lad_drive.data.yaw_rotation import yaw_offsets
    from lad_drive.training.feature_cache import cache_needs_mirrored

    cached = json.loads(manifest.read_text())
    if [float(d) for d in cached.get("yaw_offsets_deg", [])] != list(yaw_offsets(cfg.data.features)):
        return False  # yaw augmentation needs the rotated tokens of exactly its offsets (or none: smaller cache)
    return not cache_needs_mirrored(cfg) or bool(cached.get("mirrored", False))


def _dotted(tree: dict, prefix: str = "") -> dict:
    """``{recorder: {perturbation: {enabled: true}}}`` -> ``{"recorder.perturbation.enabled": True}`` (dotted keys
    stay as they are), so ``+data.generate.synth_set.recorder.perturbation.enabled=true`` works on the command line."""
    out = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            out.update(_dotted(value, f"{name}."))
        else:
            out[name] = value
    return out


def _with_encoder(cfg: DictConfig, context: dict) -> DictConfig:
    """The config with ``model.vision_encoder.checkpoint`` pointing at this run's pretrained encoder, if any, and
    ``data.features_dir`` at the feature cache the pipeline built, if any."""
    ckpt, features = context.get("encoder_checkpoint"), context.get("features_dir")
    if not ckpt and not features:
        return cfg
    cfg = cfg.copy()
    with open_dict(cfg):
        if ckpt:
            cfg.model.vision_encoder.checkpoint = ckpt
        if features:
            cfg.data.features_dir = features
    return cfg


def _checkpoint_epochs(path: Path) -> int:
    """Completed epochs recorded in a Lightning checkpoint (0 when absent)."""
    import torch

    if not path.is_file():
        return 0
    blob = torch.load(path, map_location="cpu", weights_only=True)
    return int(blob.get("epoch", -1)) + 1


def _train_until(cfg: DictConfig, context: dict, end_epoch: int, label: str) -> dict:
    from lad_drive.training.fit import fit

    last = Path(str(cfg.paths.run_dir)) / "checkpoints" / "last.ckpt"
    done = _checkpoint_epochs(last)
    if _skip(cfg) and done >= end_epoch:
        return {"last_ckpt": str(last), label: f"up to date ({done} epochs)"}
    # An explicit ckpt_path (e.g. a copied checkpoint) wins; otherwise continue this run's last.ckpt.
    resume = cfg.get("ckpt_path") or (str(last) if done > 0 else None)
    result = fit(_with_encoder(cfg, context), max_epochs=end_epoch, ckpt_path=resume)
    metrics = {k: round(v, 4) for k, v in result["metrics"].items() if k in SUMMARY_METRICS}
    return {"last_ckpt": result["last_ckpt"], "dashboard": result["dashboard"], label: metrics,
            "val_metrics": metrics}


def _curriculum_bounds(cfg: DictConfig) -> list[tuple[str, int, int]]:
    from lad_drive.training.curriculum import stage_epochs

    return stage_epochs(OmegaConf.to_container(cfg.training.curriculum.stages), int(cfg.trainer.max_epochs))


def _stage_1(cfg: DictConfig, context: dict) -> dict:
    """Curriculum stage 1 (spatial grounding, λ_action = 0) up to the stage boundary."""
    bounds = _curriculum_bounds(cfg)
    return _train_until(cfg, context, bounds[0][2], "stage1")


def _stage_2(cfg: DictConfig, context: dict) -> dict:
    """Curriculum stage 2 (semantic alignment): resumes from last.ckpt, so the callback picks stage 2 itself."""
    return _train_until(cfg, context, int(cfg.trainer.max_epochs), "stage2")


def _stage_train(cfg: DictConfig, context: dict) -> dict:
    """Both curriculum stages in one fit (the callback switches λ_action at the boundary)."""
    return _train_until(cfg, context, int(cfg.trainer.max_epochs), "train")


# --- evaluation and summary --------------------------------------------------------------------------------


def _stage_openloop(cfg: DictConfig, context: dict) -> dict:
    """Open-loop metrics of the last checkpoint on the validation shards (JSON + Markdown + figures)."""
    from lad_drive.eval.openloop import evaluate_checkpoint

    ckpt = Path(context.get("last_ckpt") or Path(str(cfg.paths.run_dir)) / "checkpoints" / "last.ckpt")
    out_dir = Path(str(cfg.paths.run_dir)) / "eval" / "openloop"
    if _skip(cfg) and _up_to_date([out_dir / "openloop.json"], [ckpt]):
        report = json.loads((out_dir / "openloop.json").read_text())
    else:
        report = evaluate_checkpoint(ckpt, out_dir=out_dir, max_batches=cfg.pipeline.get("openloop_max_batches"))
    m = report["metrics"]
    return {"openloop": {"ADE": m["ade"], "FDE": m["fde"], "minADE": m["min_ade"], "L2@avg": m["l2_avg"],
                         "action_acc": m["action_accuracy"], "macro_recall": m.get("action_macro_recall"),
                         "ECE": m["ece"]},
            "openloop_report": report["paths"]["markdown"]}


def _stage_closed_loop(cfg: DictConfig, context: dict) -> dict:
    """The embedded world's closed-loop suite with the trained checkpoint (skipped if the world is unavailable)."""
    try:
        from lad_drive.eval.closed_loop import run_suite
    except ImportError as exc:
        return {"closed_loop": f"skipped (embedded world unavailable: {exc})"}
    ckpt = context.get("last_ckpt") or str(Path(str(cfg.paths.run_dir)) / "checkpoints" / "last.ckpt")
    out_dir = Path(str(cfg.paths.run_dir)) / "eval" / "closed_loop"
    results_file = out_dir / f"{cfg.pipeline.closed_loop_suite}_seed{int(cfg.seed)}.json"
    if _skip(cfg) and _up_to_date([results_file], [Path(ckpt)]):
        return {"closed_loop": _closed_loop_summary(json.loads(results_file.read_text())),
                "closed_loop_results": str(results_file)}
    # The agent's history matches the clips the model was trained on; an experiment may change more of the agent
    # (Table 3 row 1 uses LMDrive's controller gains). Everything else comes from conf/agent.
    agent = OmegaConf.merge({"buffer": {"max_frames": int(cfg.data.max_frames)}}, cfg.get("agent") or {})
    agent_cfg = {"agent": OmegaConf.to_container(agent, resolve=True)}
    results = run_suite(str(ckpt), suite=str(cfg.pipeline.closed_loop_suite), seed=int(cfg.seed), cfg=agent_cfg,
                        out_dir=str(out_dir), max_routes=cfg.pipeline.get("closed_loop_max_routes"),
                        workers=int(cfg.pipeline.get("closed_loop_workers", 1)))
    return {"closed_loop": _closed_loop_summary(results), "closed_loop_results": str(results_file)}


def _stage_expert(cfg: DictConfig, context: dict) -> dict:
    """The privileged expert on the closed-loop stage's routes, through the same scorer: the ceiling."""
    try:
        from lad_drive.eval.expert import run_expert_suite
    except ImportError as exc:
        return {"expert": f"skipped (embedded world unavailable: {exc})"}
    suite = str(cfg.pipeline.closed_loop_suite)
    results_file = Path(str(cfg.paths.run_dir)) / "eval" / "expert" / f"{suite}_seed{int(cfg.seed)}.json"
    if _skip(cfg) and results_file.is_file():
        results = json.loads(results_file.read_text())
    else:
        results = run_expert_suite(suite, seed=int(cfg.seed), out_path=results_file,
                                   max_routes=cfg.pipeline.get("closed_loop_max_routes"))
    return {"expert": _closed_loop_summary(results), "expert_results": str(results_file)}


def _stage_intent(cfg: DictConfig, context: dict) -> dict:
    """Counterfactual spread and instruction-flip rate of the last checkpoint (lad_drive/eval/intent.py)."""
    from lad_drive.eval.intent import evaluate_intent

    ckpt = Path(context.get("last_ckpt") or Path(str(cfg.paths.run_dir)) / "checkpoints" / "last.ckpt")
    out = Path(str(cfg.paths.run_dir)) / "eval" / "intent.json"
    if _skip(cfg) and _up_to_date([out], [ckpt]):
        metrics = json.loads(out.read_text())
    else:
        metrics = evaluate_intent(ckpt, float(cfg.pipeline.get("junction_radius_m", 20.0)),
                                  max_batches=cfg.pipeline.get("openloop_max_batches"))
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(metrics, indent=1))
    return {"intent": {"spread_m": metrics["counterfactual_spread_m"], "flip_rate": metrics["instruction_flip_rate"]},
            "intent_metrics": metrics}


def _global_scores(document) -> dict | None:
    """DS / RC / IS (DS, RC 0-100 as LB1.0 prints them) of a results document's global record; None without one."""
    if not isinstance(document, dict):
        return None
    record = document.get("_checkpoint", {}).get("global_record", {})
    scores = record.get("scores", {}) if isinstance(record, dict) else {}
    if not scores:
        return None
    return {"DS": scores.get("score_composed"), "RC": scores.get("score_route"), "IS": scores.get("score_penalty")}


def _closed_loop_summary(results) -> dict | str:
    if isinstance(results, dict):
        scores = _global_scores(results)
        return scores if scores else {k: v for k, v in results.items() if isinstance(v, (int, float, str))}
    return str(results)


def _existing_dashboard(run_dir: Path) -> str | None:
    """The offline wandb run folder (sync with `wandb sync`) or the CSV metrics of an earlier training run."""
    offline = sorted((run_dir / "wandb").glob("offline-run-*")) if (run_dir / "wandb").is_dir() else []
    if offline:
        return f"{offline[-1]} (wandb offline; `wandb sync` to upload)"
    csv = run_dir / "csv" / "metrics.csv"
    return str(csv) if csv.is_file() else None


def _stage_summary(cfg: DictConfig, context: dict) -> dict:
    """A printed table of what every stage produced, plus where to look (run folder, dashboard)."""
    from rich.table import Table

    table = Table(title=f"LAD-Drive run '{cfg.run_name}'", show_lines=False)
    table.add_column("stage")
    table.add_column("result", overflow="fold")
    for name in ("llm_weights", "data", "pretrain", "feature_cache", "stage1", "stage2", "train", "openloop", "intent", "closed_loop", "expert"):
        if name not in context:
            continue
        value = context[name]
        if isinstance(value, dict):
            value = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in value.items())
        table.add_row(name, str(value))
    table.add_row("run folder", str(cfg.paths.run_dir))
    dashboard = context.get("dashboard") or _existing_dashboard(Path(str(cfg.paths.run_dir)))
    if dashboard:
        table.add_row("dashboard", str(dashboard))
    if context.get("closed_loop_results"):
        table.add_row("closed-loop results", str(context["closed_loop_results"]))
    if context.get("openloop_report"):
        table.add_row("open-loop report", str(context["openloop_report"]))
    summary_path = write_summary_json(cfg, context)
    table.add_row("summary.json", str(summary_path))
    _console().print(table)
    return {"summary": str(summary_path)}


def _scores(document: dict | None) -> dict:
    """Routes driven and DS / RC / IS of a results document, as plain floats ({} without a global record)."""
    scores = _global_scores(document)
    if scores is None:
        return {}
    routes = len(document.get("_checkpoint", {}).get("records", []))
    return {"routes": routes, **{k: float(v) for k, v in scores.items()}}


def write_summary_json(cfg: DictConfig, context: dict) -> Path:
    """``<run>/summary.json``: the run's decisive numbers in one file (schema in docs/training.md)."""
    run_dir = Path(str(cfg.paths.run_dir))
    from lad_drive.training.tracking import git_revision

    commit = git_revision(Path(__file__).resolve().parent)
    summary: dict = {"run_name": str(cfg.run_name), "seed": int(cfg.seed), "commit": commit}
    report = None
    report_path = run_dir / "eval" / "openloop" / "openloop.json"
    if report_path.is_file():
        report = json.loads(report_path.read_text())
    if report is not None:
        m = report["metrics"]
        summary["openloop"] = {"ade_m": m["ade"], "fde_m": m["fde"], "min_ade_m": m["min_ade"], "l2_avg_m": m["l2_avg"],
                               "action_accuracy": m["action_accuracy"],
                               "action_macro_recall": m.get("action_macro_recall"),
                               "action_recall": m["action_recall"], "confusion": m["confusion"], "ece": m["ece"],
                               "frames": m["num_frames"]}
    for key, results_key in (("closed_loop", "closed_loop_results"), ("expert", "expert_results")):
        path = context.get(results_key)
        if path and Path(path).is_file():
            scores = _scores(json.loads(Path(path).read_text()))
            if scores:
                summary[key] = {"suite": str(cfg.pipeline.closed_loop_suite), **scores}
    intent = context.get("intent_metrics")
    if intent is None and (run_dir / "eval" / "intent.json").is_file():
        intent = json.loads((run_dir / "eval" / "intent.json").read_text())
    if intent is not None:
        summary["counterfactual_spread_m"] = intent["counterfactual_spread_m"]
        summary["instruction_flip_rate"] = intent["instruction_flip_rate"]
        summary["intent"] = intent
    path = run_dir / "summary.json"
    path.write_text(json.dumps(_finite_or_null(summary), indent=1, allow_nan=False))
    return path


def _finite_or_null(value):
    """NaN / inf (e.g. the recall of a class absent from validation) become null: summary.json is strict JSON."""
    if isinstance(value, dict):
        return {k: _finite_or_null(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite_or_null(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


STAGES: dict[str, StageFn] = {
    "config": _write_config,
    "llm_weights": _stage_llm_weights,
    "data": _stage_data,
    "pretrain_encoder": _stage_pretrain_encoder,
    "cache_features": _stage_cache_features,
    "stage1": _stage_1,
    "stage2": _stage_2,
    "train": _stage_train,
    "openloop": _stage_openloop,
    "closed_loop": _stage_closed_loop,
    "expert": _stage_expert,
    "intent": _stage_intent,
    "summary": _stage_summary,
}


def run_pipeline(cfg: DictConfig) -> float | None:
    names = ["config", *[s for s in cfg.pipeline.stages if s != "config"]]
    unknown = [s for s in names if s not in STAGES]
    if unknown:
        raise ConfigError(f"pipeline.stages: unknown stage(s) {unknown}; available: {sorted(STAGES)}")
    console = _console()
    context: dict = {}
    t_start = time.perf_counter()
    for i, name in enumerate(names):
        console.rule(f"[bold]lad-train[/] stage {i + 1}/{len(names)}: {name}")
        t0 = time.perf_counter()
        result = STAGES[name](cfg, context) or {}
        context.update(result)
        shown = {k: v for k, v in result.items() if k not in ("val_metrics",)}
        console.print(f"[lad-train] stage {name!r} done in {time.perf_counter() - t0:.1f}s: {shown}")
    console.print(f"[lad-train] pipeline finished in {time.perf_counter() - t_start:.1f}s; run folder {cfg.paths.run_dir}")
    objective = context.get("val_metrics", {}).get("val/loss")
    return float(objective) if objective is not None else None
