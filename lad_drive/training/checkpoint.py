"""Load a trained model from a Lightning checkpoint (config, anchors and tokenizer travel inside it; frozen weights
left out of it come back from the files it names)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf

from lad_drive.errors import ConfigError


def load_system(path: str | Path, map_location: str | torch.device = "cpu"):
    """The :class:`LADDriveSystem` saved at ``path`` (``weights_only=True``: no pickled code is executed).

    Frozen parts the checkpoint left out (``training.checkpoint.frozen_weights``) are rebuilt from the files it
    records; a missing or changed file is a one-line ConfigError naming the file and its config key.
    """
    from lad_drive.training.system import LADDriveSystem

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"checkpoint {str(path)!r} not found (--ckpt / ckpt_path)")
    try:
        system = LADDriveSystem.load_from_checkpoint(str(path), map_location=map_location, weights_only=True)
    except (KeyError, TypeError) as exc:
        raise ConfigError(f"{path} is not a LAD-Drive training checkpoint ({type(exc).__name__}: {exc})") from None
    system.eval()
    return system


def load_model_from_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> tuple[Any, dict]:
    """``(model, hparams)``: the eval-mode ``nn.Module`` and the checkpoint's hyper-parameters.

    ``hparams["run_config"]`` is the fully resolved training config (data sizes, seed, ...), ``hparams["tokenizer"]``
    the tokenizer JSON, ``hparams["anchors"]`` / ``["anchor_stats"]`` the trajectory anchors.
    """
    system = load_system(path, map_location)
    return system.model, dict(system.hparams)


def checkpoint_run_config(hparams: dict):
    """The run config stored in a checkpoint as an OmegaConf node (empty when absent)."""
    return OmegaConf.create(hparams.get("run_config") or {})
