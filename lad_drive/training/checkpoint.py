"""Load a trained model from a Lightning checkpoint (config, anchors and tokenizer travel inside it; frozen weights
left out of it come back from the files it names)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf

from lad_drive.errors import ConfigError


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
    if not path.is_file():
        raise ConfigError(f"checkpoint {str(path)!r} not found (--ckpt / ckpt_path)")
    overrides = _relocated_sources(path, frozen_paths) if frozen_paths else {}
    try:
        system = LADDriveSystem.load_from_checkpoint(str(path), map_location=map_location, weights_only=True,
                                                     **overrides)
    except (KeyError, TypeError) as exc:
        raise ConfigError(f"{path} is not a LAD-Drive training checkpoint ({type(exc).__name__}: {exc})") from None
    system.eval()
    return system


def _relocated_sources(path: Path, frozen_paths: Mapping[str, str]) -> dict:
    """``frozen_sources`` of the checkpoint with the given config keys pointing at new paths (read memory-mapped:
    the weights are not loaded twice)."""
    blob = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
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
