"""Build system, data module, callbacks, loggers and trainer from a composed config, and fit.

Instantiation order follows lightning-hydra-template: data → model → callbacks → loggers → trainer. The pipeline
stages (stage 1, stage 2, the combined ``train``) and the tests call :func:`fit` with different epoch limits.
"""

from __future__ import annotations

import contextlib
import inspect
import logging
import warnings
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from lad_drive.errors import ConfigError


def anchor_paths(data_cfg: DictConfig) -> tuple[Path, Path]:
    from lad_drive.models.anchors import ANCHORS_FILE, STATS_FILE

    folder = Path(str(data_cfg.anchors_dir))
    return folder / ANCHORS_FILE, folder / STATS_FILE


def check_feature_cache(cfg: DictConfig, encoder: torch.nn.Module) -> None:
    """Refuse feature shards made with other encoder weights than the ones this config loads.

    The cache manifest records the sha256 of the encoder's weights (``model.vision_encoder.checkpoint`` as loaded
    by the model); a different checkpoint, or none, gives a different hash.
    """
    from lad_drive.data.feature_cache import read_cache_manifest
    from lad_drive.models.checkpoints import encoder_weights_sha256

    features_dir = cfg.data.get("features_dir")
    if not features_dir:
        return
    manifest = read_cache_manifest(features_dir)
    expected = encoder_weights_sha256(encoder)
    if manifest.get("encoder_sha256") != expected:
        raise ConfigError(
            f"data.features_dir {features_dir} was cached with encoder weights sha256 "
            f"{str(manifest.get('encoder_sha256'))[:12]}…, but model.vision_encoder.checkpoint="
            f"{cfg.model.vision_encoder.get('checkpoint')} gives {expected[:12]}…: re-run `lad-data cache-features`"
        )


def check_heading_head(cfg: DictConfig) -> None:
    """``model.heading_head`` learns the yaw augmentation's angle: without rotated windows its target is always 0."""
    from lad_drive.data.yaw_rotation import require_rotated_windows

    head = cfg.model.get("heading_head")
    if head is not None and bool(head.enabled):
        require_rotated_windows(cfg.data.features, "model.heading_head.enabled")


def check_drivable_head(cfg: DictConfig) -> None:
    """``model.drivable_head`` learns the embedded world's drivable-area grids; LMDrive's data has none."""
    head = cfg.model.get("drivable_head")
    if head is not None and bool(head.enabled) and str(cfg.data.get("source", "")) == "lmdrive":
        raise ConfigError("model.drivable_head learns the embedded world's road_bev grids, which LMDrive data does "
                          "not have: set model.drivable_head.enabled=false")


def build_system(cfg: DictConfig, anchors: list | None = None, anchor_stats: dict | None = None):
    from lad_drive.training.system import LADDriveSystem

    if anchors is None:
        from lad_drive.models.anchors import load_anchors

        anchors, anchor_stats = load_anchors(str(cfg.data.anchors_dir))
        anchors = anchors.tolist()
    system = LADDriveSystem(
        model_cfg=OmegaConf.to_container(cfg.model, resolve=True),
        optim_cfg=OmegaConf.to_container(cfg.optim, resolve=True),
        training_cfg=OmegaConf.to_container(cfg.training, resolve=True),
        anchors=anchors,
        anchor_stats=anchor_stats,
        run_config=OmegaConf.to_container(cfg, resolve=True),
    )
    return system


def _init_from(system, cfg: DictConfig) -> None:
    """``model.init_from`` (LMDrive's checkpoint) on a fresh start; prints what it loaded and what it skipped."""
    from lad_drive.models.checkpoints import apply_init_from

    report = apply_init_from(system.model, cfg.model)
    if report is not None:
        print(f"[lad-train] model.init_from {cfg.model.init_from}: {report.summary()}")


# Console lines Lightning prints for every Trainer that ask nothing of the user (a `make train` builds seven, so
# each came seven times): the hardware census, an advertisement, and a note on how it counts steps.
LIGHTNING_NOISE = ("GPU available:", "TPU available:", "💡 Tip:", "Loading `train_dataloader` to estimate")


class _LightningNoiseFilter(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.getMessage()).startswith(LIGHTNING_NOISE)


def quiet_lightning() -> None:
    """Drop :data:`LIGHTNING_NOISE` from Lightning's console logger (idempotent); its other lines stay."""
    log = logging.getLogger("lightning.pytorch.utilities.rank_zero")
    if not any(isinstance(f, _LightningNoiseFilter) for f in log.filters):
        log.addFilter(_LightningNoiseFilter())


def build_trainer(cfg: DictConfig, **overrides: Any) -> tuple[pl.Trainer, list]:
    from lad_drive.training.tracking import build_loggers

    quiet_lightning()
    callbacks = [instantiate(c) for c in (cfg.get("callbacks") or {}).values()]
    loggers = build_loggers(cfg)
    trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False, **overrides)
    return trainer, loggers


def _lightning_weights_only(trainer: pl.Trainer) -> dict[str, Any]:
    """``weights_only=True`` for Lightning's own load of ``ckpt_path``, where its ``fit`` takes the argument (older
    Lightning does not and uses torch's default; :func:`fit` has checked the file with ``weights_only=True`` anyway)."""
    return {"weights_only": True} if "weights_only" in inspect.signature(trainer.fit).parameters else {}


@contextlib.contextmanager
def known_lightning_warnings_silenced(resuming: bool = False):
    """Around ``trainer.fit``: the warnings Lightning prints on every fit that ask nothing of the user — the frozen
    encoder and LLM stay in eval mode on purpose (LADDriveModel.train), Lightning's own pytree helper uses a
    torch class that torch >= 2.10 deprecates, its model summary cannot size bf16 weights, and the stages of one
    run share one wandb run on purpose (lad_drive/training/tracking.py). ``resuming`` (a fit that continues a
    checkpoint, e.g. stage 2 after stage 1) also silences "Checkpoint directory ... exists and is not empty": the
    folder holds the run's own earlier checkpoints on purpose."""
    with warnings.catch_warnings():
        if resuming:
            warnings.filterwarnings("ignore", message=r"Checkpoint directory .* exists and is not empty")
        warnings.filterwarnings("ignore", message=r"Found \d+ module\(s\) in eval mode", category=UserWarning)
        warnings.filterwarnings("ignore", message=r"`isinstance\(treespec, LeafSpec\)` is deprecated",
                                category=FutureWarning)
        warnings.filterwarnings("ignore", message=r"Precision .* is not supported by the model summary")
        warnings.filterwarnings("ignore", message=r"There is a wandb run already in progress")
        yield


def fit(cfg: DictConfig, max_epochs: int | None = None, ckpt_path: str | None = None) -> dict[str, Any]:
    """Train (or continue from ``ckpt_path``) up to ``max_epochs``; returns checkpoint paths and final metrics.

    A damaged shard met mid-epoch stops the run with a one-line DamagedShardError (lad_drive.data.reader).
    """
    from lad_drive.data.datamodule import ClipDataModule
    from lad_drive.data.reader import damaged_shards_as_errors
    from lad_drive.models.checkpoints import read_checkpoint
    from lad_drive.training.checkpoint import RESUME_KEY, RESUME_KEYS
    from lad_drive.training.tracking import dashboard_location, log_metadata, run_metadata

    if ckpt_path is not None:  # checked before anything is built (and before Lightning unpickles it)
        read_checkpoint(ckpt_path, RESUME_KEYS, RESUME_KEY)
    check_heading_head(cfg)
    check_drivable_head(cfg)
    pl.seed_everything(int(cfg.seed), workers=True, verbose=False)
    system = build_system(cfg)
    if ckpt_path is None:
        _init_from(system, cfg)
    system.schedule_max_epochs = int(cfg.trainer.max_epochs)
    check_feature_cache(cfg, system.model.vision_encoder)
    datamodule = ClipDataModule(cfg.data, system.tokenizer, seed=int(cfg.seed))
    overrides = {} if max_epochs is None else {"max_epochs": int(max_epochs)}
    trainer, loggers = build_trainer(cfg, **overrides)
    with damaged_shards_as_errors(), known_lightning_warnings_silenced(resuming=ckpt_path is not None):
        if trainer.is_global_zero:
            log_metadata(loggers, run_metadata(cfg, str(cfg.data.shards_dir)))
        trainer.fit(system, datamodule=datamodule, ckpt_path=ckpt_path, **_lightning_weights_only(trainer))
    ckpt_dir = Path(str(cfg.paths.run_dir)) / "checkpoints"
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if torch.is_tensor(v) and v.numel() == 1}
    return {
        "last_ckpt": str(ckpt_dir / "last.ckpt"),
        "epochs": int(trainer.current_epoch),
        "global_step": int(trainer.global_step),
        "metrics": metrics,
        "dashboard": dashboard_location(loggers),
    }
