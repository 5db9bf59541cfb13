"""The thin LightningModule: wraps ``lad_drive.models.build_model`` (contract C3) for training and validation.

It holds no model logic. Its hyper-parameters are plain containers (config dicts, anchors as nested lists, the
tokenizer as JSON), so a checkpoint rebuilds the model with ``LADDriveSystem.load_from_checkpoint(path)`` and
nothing else, and loads with ``weights_only=True``; frozen parts loaded from files the config names are left out
and rebuilt from those files (``frozen_weights.py``). The curriculum callback sets ``lambda_action`` per epoch.
"""

from __future__ import annotations

import random
from collections.abc import Mapping, Sequence
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torch import nn

from lad_drive.errors import ConfigError
from lad_drive.eval.metrics import OpenLoopMetrics, flat_scalars
from lad_drive.models.frozen_weights import (
    FrozenWeights,
    checkpoint_policy,
    file_sources,
    plan_dropped,
    sources_hparam,
)
from lad_drive.training.optim import build_optimizer, build_scheduler, parameter_groups


def _plain(cfg: Any) -> Any:
    if isinstance(cfg, DictConfig) or OmegaConf.is_config(cfg):
        return OmegaConf.to_container(cfg, resolve=True)
    return cfg


def _portable_model_cfg(model_cfg: dict) -> dict:
    """The model config as saved in checkpoints, without the (machine-local) encoder file it was initialised from:
    the encoder's weights travel in the state dict, or, when left out (``frozen_sources``), are rebuilt from the
    file recorded there."""
    cfg = dict(model_cfg)
    vision = dict(cfg.get("vision_encoder") or {})
    if vision.get("checkpoint"):
        vision.update(checkpoint=None, require_checkpoint=False)
        cfg["vision_encoder"] = vision
    return cfg


def set_requires_grad(model: nn.Module, freeze: Sequence[str], unfreeze: Sequence[str]) -> dict[str, int]:
    """Freeze parameters under the dotted prefixes ``freeze``, then make those under ``unfreeze`` trainable.

    Returns trainable / frozen parameter counts. An unknown prefix is a config error naming the available ones.
    """
    names = [n for n, _ in model.named_parameters()]
    for key, prefixes in (("training.freeze", freeze), ("training.unfreeze", unfreeze)):
        for prefix in prefixes:
            if not any(n == prefix or n.startswith(prefix + ".") for n in names):
                top = sorted({n.split(".")[0] for n in names})
                raise ConfigError(f"{key}: no parameters under {prefix!r}; top-level modules: {top}")
    for name, param in model.named_parameters():
        if any(name == p or name.startswith(p + ".") for p in freeze):
            param.requires_grad_(False)
        if any(name == p or name.startswith(p + ".") for p in unfreeze):
            param.requires_grad_(True)
    trainable = sum(p.numel() for p in model.parameters() if p.requires_grad)
    frozen = sum(p.numel() for p in model.parameters() if not p.requires_grad)
    return {"trainable": trainable, "frozen": frozen}


def enable_gradient_checkpointing(model: nn.Module) -> int:
    """Turn on activation checkpointing in every Hugging Face submodule (the LLM); returns how many."""
    count = 0
    for module in model.modules():
        if module is not model and hasattr(module, "gradient_checkpointing_enable"):
            module.gradient_checkpointing_enable(gradient_checkpointing_kwargs={"use_reentrant": False})
            count += 1
    return count


class LADDriveSystem(pl.LightningModule):
    """Training system around one LAD-Drive (or regression-baseline) model."""

    def __init__(
        self,
        model_cfg: Mapping[str, Any],
        optim_cfg: Mapping[str, Any],
        training_cfg: Mapping[str, Any] | None = None,
        anchors: list | None = None,
        anchor_stats: Mapping[str, Any] | None = None,
        tokenizer: Mapping[str, Any] | None = None,
        run_config: Mapping[str, Any] | None = None,
        frozen_sources: Mapping[str, Mapping[str, str]] | None = None,
    ):
        """``frozen_sources`` is only passed back by ``load_from_checkpoint``: the frozen parts the checkpoint left
        out and the files (config key, path) that rebuild them (``lad_drive/models/frozen_weights.py``)."""
        super().__init__()
        from lad_drive.models.trained import model_from_hparams

        model_cfg, optim_cfg = _plain(model_cfg), _plain(optim_cfg)
        training_cfg = _plain(training_cfg) or {}
        policy = checkpoint_policy(training_cfg)
        self.model, model_cfg = model_from_hparams(model_cfg, anchors, _plain(anchor_stats), tokenizer,
                                                   _plain(frozen_sources))
        self.param_counts = set_requires_grad(
            self.model, list(training_cfg.get("freeze", []) or []), list(training_cfg.get("unfreeze", []) or [])
        )
        dropped = plan_dropped(self.model, model_cfg, policy)
        self.frozen_weights = FrozenWeights(policy, dropped, file_sources(model_cfg))
        self.save_hyperparameters({
            "model_cfg": _portable_model_cfg(model_cfg),
            "optim_cfg": optim_cfg,
            "training_cfg": training_cfg,
            "anchors": None if anchors is None else np.asarray(anchors, dtype=np.float32).tolist(),
            "anchor_stats": _plain(anchor_stats),
            "tokenizer": dict(tokenizer) if tokenizer else self.model.tokenizer.to_json_dict(),
            "run_config": _plain(run_config),
            "frozen_sources": sources_hparam(dropped),
        })
        if training_cfg.get("gradient_checkpointing", False):
            enable_gradient_checkpointing(self.model)
        self.lambda_action = float(training_cfg.get("lambda_action", 1.0))
        self.curriculum_stage = 0
        self.eval_seed = int(training_cfg.get("eval_seed", 0))
        self.val_metrics = OpenLoopMetrics(int(training_cfg.get("calibration_bins", 10)))  # summed over DDP ranks
        self.val_example: dict | None = None  # first validation batch's predictions, for the plots callback
        self.last_val_metrics: dict | None = None
        self.schedule_max_epochs: int | None = None  # set by training.fit to trainer.max_epochs of the full run

    @property
    def tokenizer(self):
        return self.model.tokenizer

    def forward(self, features: Mapping[str, torch.Tensor], generator: torch.Generator | None = None) -> dict:
        """Inference: ``model.predict`` (trajectory, modes, mode_scores, action_probs)."""
        return self.model.predict(features, generator=generator)

    # --- training -----------------------------------------------------------------------------------------

    def training_step(self, batch: Mapping[str, Any], batch_idx: int) -> torch.Tensor:
        losses = self.model.training_loss(batch["features"], batch["targets"], self.lambda_action)
        batch_size = int(batch["targets"]["waypoints"].shape[0])
        for name, value in losses.items():
            self.log(f"train/{name}", value.detach().float(), on_step=True, on_epoch=True, prog_bar=name == "loss",
                     batch_size=batch_size, sync_dist=False)
        return losses["loss"]

    # --- validation ---------------------------------------------------------------------------------------

    def on_validation_epoch_start(self) -> None:
        self.val_metrics.reset()
        self.val_example = None

    def validation_step(self, batch: Mapping[str, Any], batch_idx: int) -> None:
        """Validation draws its diffusion noise from a forked RNG: how often a run validates
        (``trainer.check_val_every_n_epoch``) never changes what it trains on."""
        with torch.random.fork_rng(devices=[]):
            self._validation_step(batch, batch_idx)

    def _validation_step(self, batch: Mapping[str, Any], batch_idx: int) -> None:
        features, targets = batch["features"], batch["targets"]
        batch_size = int(targets["waypoints"].shape[0])
        losses = self.model.training_loss(features, targets, self.lambda_action)
        for name, value in losses.items():
            # on_epoch only: one all-reduce at epoch end, so ranks with different batch counts cannot deadlock.
            self.log(f"val/{name}", value.detach().float(), on_step=False, on_epoch=True, prog_bar=name == "loss",
                     batch_size=batch_size, sync_dist=True)
        generator = torch.Generator(device=self.device).manual_seed(self.eval_seed + batch_idx)
        prediction = self.model.predict(features, generator=generator)
        self.val_metrics.update(prediction, targets, features["frame_mask"])
        if self.val_example is None:
            self.val_example = {
                "keys": list(batch.get("keys", [])),
                "instructions": list(batch.get("instructions", [])),
                "prediction": {k: v.detach().float().cpu() for k, v in prediction.items() if torch.is_tensor(v)},
                "targets": {k: v.detach().cpu() for k, v in targets.items()},
                "frame_mask": features["frame_mask"].detach().cpu(),
                "rgb_front": features["rgb_front"][:, :, :].detach().cpu() if "rgb_front" in features else None,
            }

    def on_validation_epoch_end(self) -> None:
        if not self.val_metrics.update_called:
            return
        metrics = self.val_metrics.compute()
        self.last_val_metrics = metrics
        scalars = flat_scalars(metrics, "val")
        if scalars:
            # Already summed over ranks: identical everywhere, no further sync needed.
            self.log_dict(scalars, on_step=False, on_epoch=True, sync_dist=False)

    # --- optimisation -------------------------------------------------------------------------------------

    def total_training_steps(self) -> int:
        """Optimiser steps of the *whole* planned run (``schedule_max_epochs``), not just this fit call.

        The pipeline's stage 1 fits only up to the curriculum boundary; sizing the cosine for the full run makes
        stage 1 + stage 2 follow the same LR curve as one uninterrupted fit.
        """
        steps = self.trainer.estimated_stepping_batches
        if steps is None or not np.isfinite(steps):
            raise ConfigError("cannot size the LR schedule: set trainer.max_steps or data.train_batches_per_epoch")
        planned, fitted = self.schedule_max_epochs, self.trainer.max_epochs
        if planned and fitted and fitted > 0 and self.trainer.max_steps == -1:
            steps = steps * planned / fitted
        return max(1, int(round(steps)))

    def configure_gradient_clipping(self, optimizer, gradient_clip_val=None, gradient_clip_algorithm=None) -> None:
        """Lightning's clipping, except that a side perception head (model.drivable_head) is clipped on its own:
        its loss reaches no other weight, and in the planner's norm budget its gradients shrank every other update
        (a run with the head trained a different, worse planner: docs/results.md §13). Without the head, or without
        clipping, this is Lightning's default, and the planner's clipping is unchanged by the head either way."""
        head = getattr(self.model, "drivable_head", None)
        if head is None or not gradient_clip_val:
            super().configure_gradient_clipping(optimizer, gradient_clip_val, gradient_clip_algorithm)
            return
        own = {id(p) for p in head.parameters()}
        params = [p for group in optimizer.param_groups for p in group["params"]]
        clip = (torch.nn.utils.clip_grad_value_ if getattr(gradient_clip_algorithm, "value", gradient_clip_algorithm) == "value"
                else torch.nn.utils.clip_grad_norm_)
        for part in ([p for p in params if id(p) not in own], [p for p in params if id(p) in own]):
            clip(part, float(gradient_clip_val))

    def configure_optimizers(self):
        cfg = OmegaConf.create(self.hparams.optim_cfg)
        optimizer = build_optimizer(parameter_groups(self.model, float(cfg.weight_decay)), cfg)
        scheduler = build_scheduler(optimizer, cfg, self.total_training_steps())
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step", "frequency": 1}}

    # --- checkpoints --------------------------------------------------------------------------------------

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        """Leave out the frozen file-backed parts (``training.checkpoint.frozen_weights``) and store the RNG states
        so that resuming from ``last.ckpt`` continues the run bit for bit."""
        self.frozen_weights.strip(checkpoint, self.model)
        checkpoint["lad_rng_state"] = {
            "torch": torch.get_rng_state(),
            "numpy": list(np.random.get_state()[1].tolist()),
            "numpy_pos": int(np.random.get_state()[2]),
            "python": [list(random.getstate()[1]), random.getstate()[0]],
        }

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        """Runs before the strict state-dict load (``load_from_checkpoint`` and ``ckpt_path`` resume alike): fill
        the left-out frozen parts in from the rebuilt modules, after checking their files, then restore the RNGs."""
        self.frozen_weights.restore(checkpoint, self.model)
        state = checkpoint.get("lad_rng_state")
        if not state:
            return
        torch.set_rng_state(state["torch"])
        np.random.set_state(("MT19937", np.asarray(state["numpy"], dtype=np.uint32), state["numpy_pos"], 0, 0.0))
        version, internal = state["python"][1], tuple(state["python"][0])
        random.setstate((version, internal, None))
