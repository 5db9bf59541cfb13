"""Open-loop evaluation of a checkpoint on clip shards: L2 per horizon, ADE/FDE, minADE, action accuracy and
confusion, calibration of p̂ (ECE + reliability diagram) and mode diversity, written as JSON + Markdown + PNGs.

The checkpoint alone defines the preprocessing (its resolved data config travels inside it); ``urls`` defaults
to the validation shards it was trained with.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf, open_dict
from tqdm.auto import tqdm

from lad_drive.constants import LATERAL_ACTION_SHORT, LATERAL_ACTIONS
from lad_drive.errors import ConfigError
from lad_drive.eval.metrics import OpenLoopMetrics


def eval_data_config(run_cfg: Any, urls: str | None, batch_size: int | None):
    """The checkpoint's data config for evaluation: its validation shards (or ``urls``), one process."""
    if "data" not in run_cfg:
        raise ConfigError("the checkpoint carries no data config; pass --shards and retrain with lad-train")
    data = run_cfg.data.copy()
    with open_dict(data):
        if urls:
            data.val_urls = urls
            data.features_dir = None
        if batch_size:
            data.batch_size = int(batch_size)
        data.num_workers = 0
    return data


def evaluate_checkpoint(
    ckpt: str | Path,
    urls: str | None = None,
    out_dir: str | Path | None = None,
    batch_size: int | None = None,
    max_batches: int | None = None,
    seed: int | None = None,
    num_panels: int = 4,
    progress: bool = True,
) -> dict:
    """Run the model over every clip of ``urls`` (default: the checkpoint's validation shards) and report.

    An unusable checkpoint or a damaged shard is a one-line error naming the file (exit code 2 in ``lad-eval``).
    """
    from lad_drive.data.datamodule import ClipDataModule
    from lad_drive.data.reader import damaged_shards_as_errors
    from lad_drive.models.trained import load_model_from_checkpoint

    model, hparams = load_model_from_checkpoint(ckpt)
    run_cfg = OmegaConf.create(hparams.get("run_config") or {})
    data_cfg = eval_data_config(run_cfg, urls, batch_size)
    training = hparams.get("training_cfg") or {}
    seed = int(training.get("eval_seed", 0)) if seed is None else int(seed)
    datamodule = ClipDataModule(data_cfg, model.tokenizer, seed=seed)
    datamodule.setup("validate")
    accumulator = OpenLoopMetrics(int(training.get("calibration_bins", 10)))
    example = None
    batches = 0
    loader = datamodule.val_dataloader()
    with damaged_shards_as_errors():
        for batch in tqdm(loader, desc="open-loop", unit="batch", disable=not progress):
            generator = torch.Generator().manual_seed(seed + batches)
            with torch.no_grad():
                prediction = model.predict(batch["features"], generator=generator)
            accumulator.update(prediction, batch["targets"], batch["features"]["frame_mask"])
            if example is None:
                example = {"keys": batch["keys"], "instructions": batch.get("instructions", []),
                           "prediction": {k: v.float() for k, v in prediction.items()}, "targets": batch["targets"],
                           "frame_mask": batch["features"]["frame_mask"],
                           "rgb_front": batch["features"].get("rgb_front")}
            batches += 1
            if max_batches is not None and batches >= int(max_batches):
                break
    if batches == 0:
        raise ConfigError(f"no clips in {data_cfg.val_urls}: nothing to evaluate")
    metrics = accumulator.compute()
    report = {"checkpoint": str(ckpt), "shards": str(data_cfg.val_urls), "seed": seed, "batches": batches,
              "metrics": metrics, "paths": {}}
    if out_dir is not None:
        report["paths"] = write_report(report, Path(out_dir), example, num_panels)
    return report


def _fmt(value: float | None, digits: int = 3) -> str:
    return "–" if value is None or value != value else f"{value:.{digits}f}"


def markdown_report(report: dict) -> str:
    m = report["metrics"]
    lines = [
        "# Open-loop evaluation",
        "",
        f"Checkpoint `{report['checkpoint']}` on `{report['shards']}` ({m['num_frames']} frames, seed {report['seed']}).",
        "",
        "## Trajectory (metres, highest-confidence mode unless noted)",
        "",
        "| " + " | ".join(["L2 " + h for h in m["l2"]] + ["L2 avg", "ADE", "FDE", "minADE", "minFDE", "diversity"]) + " |",
        "|" + "---|" * (len(m["l2"]) + 6),
        "| " + " | ".join([_fmt(v) for v in m["l2"].values()] + [_fmt(m["l2_avg"]), _fmt(m["ade"]), _fmt(m["fde"]),
                                                                   _fmt(m["min_ade"]), _fmt(m["min_fde"]),
                                                                   _fmt(m["mode_diversity"])]) + " |",
        "",
        "## Lateral action p̂",
        "",
        f"Accuracy {_fmt(m['action_accuracy'])}, ECE {_fmt(m['ece'])} (reliability diagram: `reliability.png`).",
        "",
        "| action | recall |",
        "|---|---|",
        *[f"| {name} | {_fmt(v)} |" for name, v in m["action_recall"].items()],
        "",
        "Confusion (rows = expert, columns = prediction):",
        "",
        "| | " + " | ".join(LATERAL_ACTION_SHORT) + " |",
        "|---|" + "---|" * len(LATERAL_ACTIONS),
        *[f"| {LATERAL_ACTION_SHORT[i]} | " + " | ".join(str(c) for c in row) + " |" for i, row in enumerate(m["confusion"])],
        "",
    ]
    return "\n".join(lines)


def write_report(report: dict, out_dir: Path, example: dict | None, num_panels: int) -> dict[str, str]:
    from lad_drive.eval.plots import example_panels, plot_confusion_matrix, plot_reliability_diagram, save_figure

    out_dir.mkdir(parents=True, exist_ok=True)
    m = report["metrics"]
    paths = {
        "json": str(out_dir / "openloop.json"),
        "markdown": str(out_dir / "openloop.md"),
        "confusion": str(save_figure(plot_confusion_matrix(m["confusion"]), out_dir / "confusion.png")),
        "reliability": str(save_figure(plot_reliability_diagram(m["reliability"], m["ece"]), out_dir / "reliability.png")),
    }
    if example is not None:
        for name, fig in example_panels(example, num_panels, prefix="panel").items():
            paths[name] = str(save_figure(fig, out_dir / f"{name}.png"))
    report = dict(report, paths=paths)
    Path(paths["json"]).write_text(json.dumps(report, indent=2, allow_nan=True))
    Path(paths["markdown"]).write_text(markdown_report(report))
    return paths
