"""The trained model of a ``lad-train`` checkpoint, without the training system that saved it (the agent and the
evaluations load through here; ``lad_drive.training.checkpoint.load_system`` gives the LightningModule)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import OmegaConf
from torch import nn

from lad_drive.errors import ConfigError
from lad_drive.models import build_model
from lad_drive.models.checkpoints import read_checkpoint
from lad_drive.models.frozen_weights import MODEL_PREFIX, FrozenWeights, apply_sources, file_sources, located_sources
from lad_drive.models.tokenizer import tokenizer_from_json_dict


def model_from_hparams(model_cfg: Mapping[str, Any], anchors=None, anchor_stats: Mapping | None = None,
                       tokenizer: Mapping | None = None, frozen_sources: Mapping | None = None) -> tuple[nn.Module, dict]:
    """``(model, model_cfg)``: the (untrained) model that a lad-train system's hyper-parameters describe, and its
    config with the frozen parts a checkpoint left out pointed back at their files."""
    if frozen_sources:
        model_cfg = apply_sources(dict(model_cfg), frozen_sources)
    model = build_model(OmegaConf.create(model_cfg),
                        None if anchors is None else torch.as_tensor(np.asarray(anchors, dtype=np.float32)),
                        anchor_stats, tokenizer_from_json_dict(dict(tokenizer)) if tokenizer else None)
    return model, model_cfg


def load_model_from_checkpoint(path: str | Path, map_location: str | torch.device = "cpu",
                               frozen_paths: Mapping[str, str] | None = None) -> tuple[nn.Module, dict]:
    """``(model, hparams)``: the eval-mode model of a lad-train checkpoint and its hyper-parameters, without the
    training system (``weights_only=True``: no pickled code is executed).

    ``hparams["run_config"]`` is the fully resolved training config (data sizes, seed, ...), ``hparams["tokenizer"]``
    the tokenizer JSON, ``hparams["anchors"]`` / ``["anchor_stats"]`` the trajectory anchors. Frozen parts the
    checkpoint left out (``training.checkpoint.frozen_weights``) are rebuilt from the files it records (sha256
    checked; a relative path is also looked up from the checkpoint's folder upward); ``frozen_paths`` ({config key:
    path}) points them at copies on another machine.
    """
    path = Path(path)
    blob = read_checkpoint(path)
    hparams = dict(blob["hyper_parameters"])
    hparams.update(located_sources(path, blob, frozen_paths))
    try:
        model, model_cfg = model_from_hparams(hparams["model_cfg"], hparams.get("anchors"), hparams.get("anchor_stats"),
                                              hparams.get("tokenizer"), hparams.get("frozen_sources"))
    except (KeyError, TypeError) as exc:
        raise ConfigError(f"{path} is not a LAD-Drive training checkpoint ({type(exc).__name__}: {exc})") from None
    FrozenWeights("auto", [], file_sources(model_cfg)).restore(blob, model)
    prefix = MODEL_PREFIX + "."
    model.load_state_dict({k[len(prefix):]: v for k, v in blob["state_dict"].items() if k.startswith(prefix)})
    return model.to(map_location).eval(), hparams


def checkpoint_run_config(hparams: dict):
    """The run config stored in a checkpoint as an OmegaConf node (empty when absent)."""
    return OmegaConf.create(hparams.get("run_config") or {})
