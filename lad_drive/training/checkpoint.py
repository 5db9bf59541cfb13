"""Load a trained :class:`LADDriveSystem` from a Lightning checkpoint (to resume or inspect a run). The model
alone, without the training system, is ``lad_drive.models.checkpoints.load_model_from_checkpoint``."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import torch

from lad_drive.errors import ConfigError
from lad_drive.models.checkpoints import read_checkpoint
from lad_drive.models.frozen_weights import located_sources

# How the user names a checkpoint to resume (`lad-train ckpt_path=`), and what resuming its run needs.
RESUME_KEY = "ckpt_path"
RESUME_KEYS = ("state_dict", "hyper_parameters", "epoch", "global_step", "optimizer_states", "loops")


def load_system(path: str | Path, map_location: str | torch.device = "cpu",
                frozen_paths: Mapping[str, str] | None = None):
    """The :class:`LADDriveSystem` saved at ``path`` (``weights_only=True``: no pickled code is executed).

    Frozen parts the checkpoint left out (``training.checkpoint.frozen_weights``) are rebuilt from the files it
    records (a relative path is also looked up from the checkpoint's folder upward, so a run's checkpoints load from
    any working directory); a missing or changed file is a one-line ConfigError naming the file and its config key.
    ``frozen_paths`` ({config key: path}, e.g. ``{"model.llm.path": "models/llava-v1.5-7b"}``) points them at copies on
    another machine; the copies must hold the same weights (sha256 checked).
    """
    from lad_drive.training.system import LADDriveSystem

    path = Path(path)
    blob = read_checkpoint(path)
    overrides = located_sources(path, blob, frozen_paths)
    try:
        system = LADDriveSystem.load_from_checkpoint(str(path), map_location=map_location, weights_only=True,
                                                     **overrides)
    except (KeyError, TypeError) as exc:
        raise ConfigError(f"{path} is not a LAD-Drive training checkpoint ({type(exc).__name__}: {exc})") from None
    system.eval()
    return system
