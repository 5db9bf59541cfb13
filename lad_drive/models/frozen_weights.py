"""Leave frozen, file-backed sub-modules out of Lightning checkpoints and rebuild them from their files on load.

At paper size every checkpoint would otherwise carry the frozen 7B LLM (~13 GB in bf16) and the frozen LMDrive
encoder, although both are exact copies of files the config already names. ``training.checkpoint.frozen_weights``:

* ``auto`` (default): drop every fully frozen part whose weights come from a file (``model.llm.path``,
  ``model.vision_encoder.checkpoint``); keep frozen parts that were randomly initialised (the tiny config's Llama),
  because nothing could rebuild them.
* ``keep``: store everything (self-contained checkpoints).
* ``drop``: like ``auto``, but a frozen part without a source file is a ConfigError instead of being kept.

The checkpoint records, per dropped part, its state-dict prefix, the config key and path of its source, and the
sha256 of its weights as loaded (the feature cache's ``encoder_weights_sha256``, so a re-saved file with identical
tensors still matches). Loading rebuilds the part from the file, verifies the hash and fills the left-out keys back
in, so the strict state-dict load, ``load_from_checkpoint`` and ``ckpt_path`` resume all work unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from torch import nn

from lad_drive.errors import ConfigError
from lad_drive.models.checkpoints import encoder_weights_sha256

POLICIES = ("auto", "keep", "drop")
POLICY_KEY = "training.checkpoint.frozen_weights"
RECORD_KEY = "lad_frozen_weights"  # top-level entry of the Lightning checkpoint dict
MODEL_PREFIX = "model"  # the system's attribute holding the LADDriveModel (state-dict prefix "model.")


@dataclass(frozen=True)
class FrozenSource:
    """A sub-module of the model whose weights are read from a file the config names."""

    module: str       # attribute of the model, e.g. "vision_encoder"
    config_key: str   # e.g. "model.vision_encoder.checkpoint"
    path: str

    @property
    def prefix(self) -> str:
        """Its prefix in the system's state dict."""
        return f"{MODEL_PREFIX}.{self.module}"


def checkpoint_policy(training_cfg: Mapping[str, Any]) -> str:
    """``training.checkpoint.frozen_weights`` (``auto`` when the block is absent, e.g. in older checkpoints)."""
    policy = str(((training_cfg.get("checkpoint") or {}).get("frozen_weights")) or "auto")
    if policy not in POLICIES:
        raise ConfigError(f"{POLICY_KEY} must be one of {'|'.join(POLICIES)}, got {policy!r}")
    return policy


def file_sources(model_cfg: Mapping[str, Any]) -> dict[str, FrozenSource]:
    """The model's parts that load their weights from a file named in ``model_cfg``, by attribute name."""
    sources: dict[str, FrozenSource] = {}
    vision = model_cfg.get("vision_encoder") or {}
    if vision.get("checkpoint"):
        sources["vision_encoder"] = FrozenSource("vision_encoder", "model.vision_encoder.checkpoint",
                                                 str(vision["checkpoint"]))
    llm = model_cfg.get("llm") or {}
    if llm.get("source") == "pretrained" and llm.get("path"):
        sources["llm"] = FrozenSource("llm", "model.llm.path", str(llm["path"]))
    return sources


def fully_frozen(module: nn.Module) -> bool:
    """It has parameters and none of them trains."""
    params = list(module.parameters())
    return bool(params) and not any(p.requires_grad for p in params)


def plan_dropped(model: nn.Module, model_cfg: Mapping[str, Any], policy: str) -> list[FrozenSource]:
    """The parts a checkpoint will leave out, decided once the freezing config has been applied."""
    if policy == "keep":
        return []
    sources = file_sources(model_cfg)
    frozen = [name for name, child in model.named_children() if fully_frozen(child)]
    unrebuildable = [f"model.{name}" for name in frozen if name not in sources]
    if policy == "drop" and unrebuildable:
        raise ConfigError(f"{POLICY_KEY}=drop: frozen but randomly initialised (no weight file in the config), so "
                          f"they could not be rebuilt: {', '.join(unrebuildable)}; use auto or keep")
    return [sources[name] for name in frozen if name in sources]


def apply_sources(model_cfg: dict, sources: Mapping[str, Mapping[str, str]]) -> dict:
    """``model_cfg`` pointing the dropped parts back at their files (the saved model config omits local paths)."""
    cfg = {k: dict(v) if isinstance(v, Mapping) else v for k, v in model_cfg.items()}
    for module, source in sources.items():
        path = Path(str(source["path"])).expanduser()
        if not path.exists():
            raise ConfigError(f"this checkpoint left out the frozen model.{module} weights, to be rebuilt from "
                              f"{source['config_key']}={str(path)!r}, which is missing: restore it or relocate it with load_system(frozen_paths=...)")
        if module == "vision_encoder":
            cfg["vision_encoder"]["checkpoint"] = str(path)
        elif module == "llm":
            cfg["llm"].update(source="pretrained", path=str(path))
        else:
            raise ConfigError(f"checkpoint names an unknown frozen weight source model.{module}")
    return cfg


def located_sources(path: Path, blob: Mapping[str, Any], frozen_paths: Mapping[str, str] | None = None) -> dict:
    """``{"frozen_sources": ...}`` of the checkpoint ``blob`` (read from ``path``) as loading should use them ({}
    when it left nothing out).

    ``frozen_paths`` ({config key: path}) points parts at copies on another machine. A relative path that does not
    exist from the working directory is looked up from the checkpoint's folder and each folder above it: a run
    records its files relative to where it ran (``data/embedded/encoder/encoder.pt``), so without this its
    checkpoints would load only from that folder. The weights' sha256 still decides whether a file found is theirs.
    """
    sources = {k: dict(v) for k, v in ((blob.get("hyper_parameters") or {}).get("frozen_sources") or {}).items()}
    by_key = {source["config_key"]: source for source in sources.values()}
    for key, new_path in (frozen_paths or {}).items():
        if key not in by_key:
            raise ConfigError(f"{path} left out no frozen weights under {key} (it left out: {sorted(by_key) or 'none'})")
        by_key[key]["path"] = str(new_path)
    for source in sources.values():
        source["path"] = _beside_checkpoint(Path(path), str(source["path"]))
    return {"frozen_sources": sources} if sources else {}


def _beside_checkpoint(checkpoint: Path, recorded: str) -> str:
    """``recorded`` if it exists (or is absolute), else the first ``<folder>/<recorded>`` that exists for the
    checkpoint's folder and its parents, else ``recorded`` (the missing-file error then names it)."""
    relative = Path(recorded).expanduser()
    if relative.is_absolute() or relative.exists():
        return recorded
    for folder in checkpoint.resolve().parents:
        if (folder / relative).exists():
            return str(folder / relative)
    return recorded


def sources_hparam(dropped: list[FrozenSource]) -> dict[str, dict[str, str]]:
    """The plan as plain containers for the checkpoint's hyper-parameters."""
    return {s.module: {"config_key": s.config_key, "path": s.path} for s in dropped}


class FrozenWeights:
    """Strips the planned parts from a checkpoint on save and puts them back (verified) on load.

    Frozen weights never change during training (no optimiser state, eval mode), so each part's hash is computed
    once, on the first save or load, and reused for ``last.ckpt`` every epoch.
    """

    def __init__(self, policy: str, dropped: list[FrozenSource], sources: Mapping[str, FrozenSource]):
        self.policy = policy
        self.dropped = list(dropped)
        self.sources = dict(sources)  # every file-backed part of the current model, dropped or not
        self._hashes: dict[str, str] = {}

    def _hash(self, model: nn.Module, source: FrozenSource) -> str:
        if source.module not in self._hashes:
            self._hashes[source.module] = encoder_weights_sha256(getattr(model, source.module))
        return self._hashes[source.module]

    def strip(self, checkpoint: dict, model: nn.Module) -> None:
        """Remove the dropped parts' tensors from ``checkpoint["state_dict"]`` and record what was removed."""
        state = checkpoint.get("state_dict", {})
        entries = []
        for source in self.dropped:
            if not fully_frozen(getattr(model, source.module)):
                continue  # unfrozen after planning: its weights are trained, so they must travel
            keys = [k for k in state if k.startswith(source.prefix + ".")]
            for key in keys:
                del state[key]
            entries.append({**asdict(source), "prefix": source.prefix, "num_tensors": len(keys),
                            "weights_sha256": self._hash(model, source)})
        checkpoint[RECORD_KEY] = {"policy": self.policy, "dropped": entries}

    def restore(self, checkpoint: dict, model: nn.Module) -> None:
        """Check the rebuilt parts against the recorded hashes, then fill their keys into the checkpoint's state."""
        record = checkpoint.get(RECORD_KEY) or {}
        state = checkpoint.setdefault("state_dict", {})
        for entry in record.get("dropped", []):
            module = entry["module"]
            part = getattr(model, module, None)
            if part is None:
                raise ConfigError(f"the checkpoint left out model.{module}, which this model does not have")
            source = self.sources.get(module)
            key = entry["config_key"]
            if source is None:
                raise ConfigError(f"the checkpoint left out the frozen model.{module} weights, but {key} names no "
                                  f"file here: set {key}={entry['path']!r} (the file it was trained with)")
            actual = self._hash(model, source)
            if actual != entry["weights_sha256"]:
                raise ConfigError(f"{key}={source.path!r} changed since the checkpoint was saved: its weights hash "
                                  f"{actual[:12]}…, the checkpoint expects {entry['weights_sha256'][:12]}… "
                                  f"(trained with {entry['path']!r})")
            for name, tensor in part.state_dict().items():
                state.setdefault(f"{entry['prefix']}.{name}", tensor)
