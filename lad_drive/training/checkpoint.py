"""Load a trained model from a Lightning checkpoint (config, anchors and tokenizer travel inside it; frozen weights
left out of it come back from the files it names)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf

from lad_drive.errors import ConfigError
from lad_drive.models.checkpoints import load_weights_only

# How the user names a checkpoint to evaluate (`lad-eval --ckpt`) or to resume (`lad-train ckpt_path=`).
CKPT_KEY = "--ckpt / ckpt_path"
RESUME_KEY = "ckpt_path"
# What a lad-train checkpoint must hold to be loaded as a model, and what resuming its run needs on top.
MODEL_KEYS = ("state_dict", "hyper_parameters")
RESUME_KEYS = ("state_dict", "hyper_parameters", "epoch", "global_step", "optimizer_states", "loops")


def read_checkpoint(path: str | Path, required: Sequence[str] = MODEL_KEYS, config_key: str = CKPT_KEY) -> dict:
    """The checkpoint dict at ``path``, checked before anything else touches the file.

    Loaded with ``weights_only=True`` (a pickle that would run code is refused, whatever the torch default or
    ``TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD`` say); a missing, empty, truncated or foreign file, or one without the
    ``required`` entries, is a one-line ConfigError naming the file and ``config_key``.
    """
    blob = load_weights_only(path, config_key)
    if not isinstance(blob, dict):
        raise ConfigError(f"{path}: holds a {type(blob).__name__}, not a lad-train checkpoint ({config_key})")
    missing = [key for key in required if key not in blob]
    if missing:
        raise ConfigError(f"{path}: not a lad-train checkpoint (it has no {', '.join(missing)}) ({config_key})")
    return blob


def load_system(path: str | Path, map_location: str | torch.device = "cpu",
                frozen_paths: Mapping[str, str] | None = None):
    """The :class:`LADDriveSystem` saved at ``path`` (``weights_only=True``: no pickled code is executed).

    Frozen parts the checkpoint left out (``training.checkpoint.frozen_weights``) are rebuilt from the files it
    records; a missing or changed file is a one-line ConfigError naming the file and its config key.
    ``frozen_paths`` ({config key: path}, e.g. ``{"model.llm.path": "models/llava-v1.5-7b"}``) points them at copies on
    another machine; the copies must hold the same weights (sha256 checked).
    """
    from lad_drive.training.system import LADDriveSystem

    path = Path(path)
    blob = read_checkpoint(path)
    overrides = _relocated_sources(path, blob, frozen_paths) if frozen_paths else {}
    try:
        system = LADDriveSystem.load_from_checkpoint(str(path), map_location=map_location, weights_only=True,
                                                     **overrides)
    except (KeyError, TypeError) as exc:
        raise ConfigError(f"{path} is not a LAD-Drive training checkpoint ({type(exc).__name__}: {exc})") from None
    system.eval()
    return system


def _relocated_sources(path: Path, blob: Mapping[str, Any], frozen_paths: Mapping[str, str]) -> dict:
    """``frozen_sources`` of the checkpoint ``blob`` (read from ``path``) with the given config keys pointing at new
    paths."""
    sources = {k: dict(v) for k, v in ((blob.get("hyper_parameters") or {}).get("frozen_sources") or {}).items()}
    by_key = {source["config_key"]: source for source in sources.values()}
    for key, new_path in frozen_paths.items():
        if key not in by_key:
            raise ConfigError(f"{path} left out no frozen weights under {key} (it left out: {sorted(by_key) or 'none'})")
        by_key[key]["path"] = str(new_path)
    return {"frozen_sources": sources}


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
