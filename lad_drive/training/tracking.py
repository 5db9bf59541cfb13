"""Experiment tracking: loggers from config (CSV always, wandb offline unless an API key is set), images, metadata.

Images are always written as PNGs under ``<run_dir>/plots`` (readable without any tracking service) and
additionally sent to wandb / TensorBoard when those loggers are active.
"""

from __future__ import annotations

import json
import subprocess
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hydra.utils import instantiate
from lightning.pytorch.callbacks import Callback
from lightning.pytorch.loggers import CSVLogger, Logger, TensorBoardLogger, WandbLogger
from matplotlib.figure import Figure
from omegaconf import DictConfig, OmegaConf

from lad_drive.training.plots import save_figure


def build_loggers(cfg: DictConfig) -> list[Logger]:
    """Instantiate ``cfg.logger``; a CSV logger is added whenever any logger is configured (CSV always)."""
    loggers: list[Logger] = [instantiate(c) for c in (cfg.get("logger") or {}).values()]
    if loggers and not any(isinstance(lg, CSVLogger) for lg in loggers):
        loggers.append(CSVLogger(save_dir=cfg.paths.run_dir, name="csv", version=""))
    return loggers


def git_revision(repo_dir: str | Path = ".") -> str | None:
    """The commit the code runs from (logged with every run), or None outside a git checkout."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo_dir, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def run_metadata(cfg: DictConfig, manifest_path: str | Path | None = None) -> dict[str, Any]:
    """Resolved config, git SHA and the shard manifest's identity: what a run needs to be reproduced."""
    meta: dict[str, Any] = {"config": OmegaConf.to_container(cfg, resolve=True), "git_sha": git_revision()}
    if manifest_path and Path(manifest_path).is_file():
        manifest = json.loads(Path(manifest_path).read_text())
        shards = manifest.get("shards", [])
        meta["data_manifest"] = {
            "path": str(manifest_path),
            "num_shards": len(shards),
            "sha256": {s.get("name", str(i)): s.get("sha256") for i, s in enumerate(shards) if isinstance(s, Mapping)},
        }
    return meta


def log_metadata(loggers: list[Logger], metadata: Mapping[str, Any]) -> None:
    for logger in loggers:
        if isinstance(logger, WandbLogger):
            logger.experiment.config.update(dict(metadata), allow_val_change=True)
        elif not isinstance(logger, CSVLogger):
            logger.log_hyperparams({"git_sha": metadata.get("git_sha")})


def log_figures(loggers: list[Logger], figures: Mapping[str, Figure], plots_dir: str | Path, step: int) -> dict[str, str]:
    """Save every figure as ``<plots_dir>/<name>_step<step>.png`` and forward it to image-capable loggers."""
    paths: dict[str, str] = {}
    for name, fig in figures.items():
        for logger in loggers:
            if isinstance(logger, TensorBoardLogger):
                logger.experiment.add_figure(name, fig, global_step=step, close=False)
        path = save_figure(fig, Path(plots_dir) / f"{name.replace('/', '_')}_step{step:06d}.png")
        paths[name] = str(path)
        for logger in loggers:
            if isinstance(logger, WandbLogger):
                logger.log_image(key=name, images=[str(path)], step=step)
    return paths


def dashboard_location(loggers: list[Logger]) -> str | None:
    """Where to look at the run: the wandb run URL or offline folder, else the CSV metrics file."""
    for logger in loggers:
        if isinstance(logger, WandbLogger):
            run = logger.experiment
            url = getattr(run, "url", None)
            return url or getattr(run, "dir", None)
    for logger in loggers:
        if isinstance(logger, CSVLogger):
            return str(Path(logger.log_dir) / "metrics.csv")
    return None


def validation_figures(system, num_panels: int) -> dict[str, Figure]:
    """Fig.-4 panels of the first validation clips, the confusion matrix and the reliability diagram."""
    from lad_drive.training.plots import plot_confusion_matrix, plot_reliability_diagram

    figures: dict[str, Figure] = {}
    metrics = system.last_val_metrics
    if metrics:
        figures["val/confusion_matrix"] = plot_confusion_matrix(metrics["confusion"])
        figures["val/reliability"] = plot_reliability_diagram(metrics["reliability"], metrics.get("ece"))
    example = system.val_example
    if example:
        figures.update(example_panels(example, num_panels, prefix="val/qualitative"))
    return figures


def example_panels(example: Mapping[str, Any], num_panels: int, prefix: str) -> dict[str, Figure]:
    """One panel per clip (its last valid frame) from a stored batch of predictions."""
    import numpy as np

    from lad_drive.constants import IMAGENET_MEAN, IMAGENET_STD
    from lad_drive.training.plots import plot_qualitative_panel

    pred, targets, mask = example["prediction"], example["targets"], example["frame_mask"]
    figures: dict[str, Figure] = {}
    for b in range(min(num_panels, mask.shape[0])):
        t = int(mask[b].nonzero().max()) if mask[b].any() else 0
        image = None
        rgb = example.get("rgb_front")
        if rgb is not None:
            img = rgb[b, t].float().permute(1, 2, 0).numpy() * np.array(IMAGENET_STD) + np.array(IMAGENET_MEAN)
            image = (np.clip(img, 0, 1) * 255).astype(np.uint8)
        label = int(targets["lateral_action"][b, t]) if "lateral_action" in targets else None
        keys = example.get("keys") or []
        figures[f"{prefix}_{b}"] = plot_qualitative_panel(
            pred["modes"][b, t].numpy(), pred["mode_scores"][b, t].numpy(), targets["waypoints"][b, t].numpy(),
            pred["action_probs"][b, t].numpy() if "action_probs" in pred else None,
            gt_action=label if label is not None and label >= 0 else None,
            instruction=str(example.get("instructions", [""] * (b + 1))[b]) if example.get("instructions") else "",
            image=image, title=f"{keys[b] if b < len(keys) else ''} frame {t}",
        )
    return figures


class ValidationFiguresCallback(Callback):
    """After validation (rank 0, every ``every_n_epochs``): write and log the figures of :func:`validation_figures`."""

    def __init__(self, every_n_epochs: int = 1, num_panels: int = 2, plots_dir: str | None = None):
        self.every_n_epochs = max(1, int(every_n_epochs))
        self.num_panels = int(num_panels)
        self.plots_dir = plots_dir

    def _plots_dir(self, trainer) -> str:
        return self.plots_dir or str(Path(trainer.default_root_dir) / "plots")

    def on_fit_start(self, trainer, pl_module) -> None:
        """The anchors the diffusion decoder refines, once per run."""
        from lad_drive.training.plots import plot_anchors

        anchors = pl_module.hparams.get("anchors")
        if not trainer.is_global_zero or anchors is None:
            return
        stats = pl_module.hparams.get("anchor_stats") or {}
        fig = plot_anchors(anchors, stats.get("normalisation"))
        log_figures(list(trainer.loggers), {"anchors": fig}, self._plots_dir(trainer), trainer.global_step)

    def on_validation_end(self, trainer, pl_module) -> None:
        # on_validation_end runs after the module's on_validation_epoch_end has computed the metrics.
        if trainer.sanity_checking or not trainer.is_global_zero:
            return
        if (trainer.current_epoch + 1) % self.every_n_epochs:
            return
        figures = validation_figures(pl_module, self.num_panels)
        log_figures(list(trainer.loggers), figures, self._plots_dir(trainer), trainer.global_step)
