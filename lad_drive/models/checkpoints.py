"""Checkpoint interop: LMDrive's vision encoder, LLaVA/LLaMA folders and the released LAD-Drive ``model`` dict.

Each loader maps keys explicitly, lists every key it ignores (by name, with the reason), and is strict by
default: a missing, unexpected or mis-shaped key raises :class:`ConfigError` with the list. Formats are those of
``shared/reference/manifests/`` (the tests build random state dicts from those manifests and load them).
"""

from __future__ import annotations

import hashlib
import json
import pickle
import re
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from lad_drive.errors import ConfigError

# --- reports -------------------------------------------------------------------------------------------------


@dataclass
class LoadReport:
    """What a loader did: tensors loaded, keys the file lacked / had extra, keys ignored on purpose (by reason)."""

    loaded: int = 0
    missing: list[str] = field(default_factory=list)
    unexpected: list[str] = field(default_factory=list)
    mismatched: list[str] = field(default_factory=list)
    ignored: dict[str, list[str]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not (self.missing or self.unexpected or self.mismatched)

    def summary(self) -> str:
        parts = [f"loaded {self.loaded}", f"missing {len(self.missing)}", f"unexpected {len(self.unexpected)}",
                 f"mismatched {len(self.mismatched)}"]
        parts += [f"ignored {len(keys)} ({reason})" for reason, keys in self.ignored.items()]
        return ", ".join(parts + self.notes)

    def raise_if_failed(self, what: str) -> None:
        if self.ok:
            return
        listing = "; ".join(f"{name}: {keys[:5]}{' …' if len(keys) > 5 else ''}" for name, keys in
                            (("missing", self.missing), ("unexpected", self.unexpected),
                             ("mismatched", self.mismatched)) if keys)
        raise ConfigError(f"{what} does not match the model ({self.summary()}): {listing}")


def load_into(module: nn.Module, state: dict[str, torch.Tensor], report: LoadReport, strict: bool, what: str,
               scope: tuple[str, ...] = ()) -> None:
    """Compare ``state`` with the module's own keys (minus those starting with ``scope``), then load."""
    own = {k: v for k, v in module.state_dict().items() if not (scope and k.startswith(scope))}
    report.missing = sorted(set(own) - set(state))
    report.unexpected = sorted(report.unexpected + sorted(set(state) - set(own)))
    report.mismatched = sorted(k for k in set(own) & set(state) if tuple(own[k].shape) != tuple(state[k].shape))
    if strict:
        report.raise_if_failed(what)
    usable = {k: v for k, v in state.items() if k in own and k not in report.mismatched}
    assign = any(t.is_meta for t in own.values())
    module.load_state_dict(usable, strict=False, assign=assign)
    report.loaded = len(usable)


# --- reading checkpoint files ----------------------------------------------------------------------------------

# What torch.load raises on a file that is not a checkpoint: truncated zip (RuntimeError), empty or cut legacy
# pickle (EOFError), random bytes (KeyError / UnpicklingError), a pickle the weights-only unpickler refuses.
_UNREADABLE = (RuntimeError, EOFError, KeyError, ValueError, pickle.UnpicklingError, zipfile.BadZipFile, OSError)
# Lines of torch's error text that advise loading with ``weights_only=False``: never repeated to the user.
_TORCH_ADVICE = ("weights_only", "Weights only", "Check the documentation", "file an issue")
_BLOCKED_GLOBAL = re.compile(r"GLOBAL ([\w.]+)")


def _torch_reason(exc: BaseException) -> str:
    """The first sentence of torch's error that says what is wrong (not how to load the file anyway)."""
    lines = [line.strip() for line in str(exc).splitlines()]
    kept = [line for line in lines if line and not any(advice in line for advice in _TORCH_ADVICE)]
    reason = kept[0].split(". ")[0].rstrip(".") if kept else ""
    return f"{type(exc).__name__}: {reason}" if reason else type(exc).__name__


def load_weights_only(path: str | Path, config_key: str | None = None) -> Any:
    """``torch.load(path, weights_only=True)`` on CPU, every failure one :class:`ConfigError` line naming the file.

    Explicit ``weights_only=True`` is what keeps a crafted pickle from running code: it holds whatever the torch
    default or ``TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD`` say. A refused file is reported as refused, never with torch's
    advice to retry with ``weights_only=False``. Zip checkpoints (all ``torch.save`` writes) are memory-mapped,
    so checking a large one costs no extra memory.
    """
    path = Path(path)
    key = f" ({config_key})" if config_key else ""
    if not path.is_file():
        raise ConfigError(f"checkpoint {str(path)!r} not found{key}")
    if path.stat().st_size == 0:
        raise ConfigError(f"{path}: empty file, not a checkpoint{key}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True, mmap=zipfile.is_zipfile(path))
    except pickle.UnpicklingError as exc:
        blocked = _BLOCKED_GLOBAL.search(str(exc))
        if blocked is None:
            raise ConfigError(f"{path}: not a readable PyTorch checkpoint ({_torch_reason(exc)}){key}") from None
        raise ConfigError(f"{path}: refused: it pickles {blocked.group(1)}, not only tensors and plain data, and "
                          f"unpickling such a file can run code{key}") from None
    except _UNREADABLE as exc:
        raise ConfigError(f"{path}: not a readable PyTorch checkpoint, truncated or damaged "
                          f"({_torch_reason(exc)}){key}") from None


def read_state_dict(source, inner_key: str | None = None, config_key: str | None = None) -> dict[str, torch.Tensor]:
    """A state dict from a path (:func:`load_weights_only`) or a dict; ``inner_key`` picks a sub-dict."""
    if isinstance(source, (str, Path)):
        source = load_weights_only(source, config_key)
    if inner_key is not None and inner_key in source:
        source = source[inner_key]
    return dict(source)


# --- lad-train checkpoints ----------------------------------------------------------------------------------

# How the user names a checkpoint to evaluate (`lad-eval --ckpt`) or to resume (`lad-train ckpt_path=`).
CKPT_KEY = "--ckpt / ckpt_path"
# What a lad-train checkpoint must hold to be loaded as a model.
MODEL_KEYS = ("state_dict", "hyper_parameters")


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


# --- LMDrive vision encoder ----------------------------------------------------------------------------------

BACKBONE_PREFIX = "rgb_backbone."
BACKBONE_ALIAS_PREFIX = "rgb_patch_embed.backbone."


def resolve_backbone_alias(state: dict[str, torch.Tensor], report: LoadReport) -> dict[str, torch.Tensor]:
    """The ResNet is one module under two names; fill whichever prefix a file lacks, and check both agree."""
    state = dict(state)
    primary = {k[len(BACKBONE_PREFIX):]: v for k, v in state.items() if k.startswith(BACKBONE_PREFIX)}
    alias = {k[len(BACKBONE_ALIAS_PREFIX):]: v for k, v in state.items() if k.startswith(BACKBONE_ALIAS_PREFIX)}
    if primary and alias:
        differing = [k for k in primary if k in alias and not primary[k].is_meta
                     and not torch.equal(primary[k], alias.get(k, primary[k]))]
        if differing:
            raise ConfigError(f"the two ResNet copies in the encoder checkpoint differ (e.g. {differing[0]})")
        report.notes.append(f"aliased ResNet copy verified ({len(alias)} tensors)")
    elif primary or alias:
        source, target = (primary, BACKBONE_ALIAS_PREFIX) if primary else (alias, BACKBONE_PREFIX)
        state.update({target + k: v for k, v in source.items()})
        report.notes.append(f"aliased ResNet copy filled from the other prefix ({len(source)} tensors)")
    return state


def load_lmdrive_vision_encoder(encoder: nn.Module, source, strict: bool = True) -> LoadReport:
    """LMDrive ``vision-encoder-r50.pth.tar`` (key ``state_dict``) → :class:`LMDriveVisionEncoder`, strict."""
    report = LoadReport()
    state = resolve_backbone_alias(read_state_dict(source, "state_dict"), report)
    load_into(encoder, state, report, strict, "LMDrive vision-encoder checkpoint (model.vision_encoder.checkpoint)")
    return report


def load_vision_encoder_weights(encoder: nn.Module, vcfg) -> LoadReport:
    """``model.vision_encoder.checkpoint`` into ``encoder``: LMDrive's released encoder (strict, aliased ResNet
    handled) or a pretrained small encoder. The model and the feature cache load through here, so the weights (and
    their hash) are the same."""
    if vcfg.kind == "lmdrive":
        return load_lmdrive_vision_encoder(encoder, vcfg.checkpoint)
    report = LoadReport()
    load_into(encoder, read_state_dict(vcfg.checkpoint, "state_dict"), report, True,
              "vision-encoder checkpoint (model.vision_encoder.checkpoint)")
    return report


def build_encoder(model_cfg) -> nn.Module:
    """The configured vision encoder with its weights (``model.vision_encoder.checkpoint``), without the LLM."""
    from lad_drive.models.vision import build_vision_encoder

    vcfg = model_cfg.vision_encoder
    encoder = build_vision_encoder(vcfg)
    if vcfg.get("checkpoint"):
        load_vision_encoder_weights(encoder, vcfg)
    return encoder.eval()


def encoder_weights_sha256(encoder: nn.Module) -> str:
    """sha256 over the encoder's state dict (names, dtypes, shapes and values): identifies the weights exactly."""
    digest = hashlib.sha256()
    for name, tensor in sorted(encoder.state_dict().items()):
        t = tensor.detach().cpu().contiguous().reshape(-1)
        digest.update(f"{name}|{t.dtype}|{tuple(tensor.shape)}".encode())
        digest.update(t.view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return digest.hexdigest()


# --- LLaVA / LLaMA folders ------------------------------------------------------------------------------------

LLAMA_IGNORED = (
    ("lm_head.", "language-model head; the readout uses hidden states"),
    ("model.mm_projector.", "LLaVA multimodal projector (CLIP features are not used)"),
    ("rotary_emb.inv_freq", "rotary buffer, recomputed by transformers"),
)


def llama_state_to_model(state: dict[str, torch.Tensor], model: nn.Module, strict: bool = True) -> LoadReport:
    """``LlamaForCausalLM``-style keys (``model.*``) → our ``LlamaModel``; extras ignored by name; the embedding
    grows to the tokenizer's vocabulary (the new ``[PAD]`` rows start at the mean embedding)."""
    report = LoadReport()
    mapped: dict[str, torch.Tensor] = {}
    for key, value in state.items():
        reason = next((why for pattern, why in LLAMA_IGNORED if pattern in key), None)
        if reason is not None:
            report.ignored.setdefault(reason, []).append(key)
        elif key.startswith("model."):
            mapped[key[len("model."):]] = value
        else:
            mapped[key] = value
    embed = mapped.get("embed_tokens.weight")
    vocab = model.config.vocab_size
    if embed is not None and embed.shape[0] < vocab:
        extra = embed.float().mean(0, keepdim=True).to(embed.dtype).expand(vocab - embed.shape[0], -1)
        mapped["embed_tokens.weight"] = torch.cat([embed, extra])
        report.notes.append(f"embedding resized {embed.shape[0]} → {vocab}")
    load_into(model, mapped, report, strict, "LLM weights (model.llm.path)")
    return report


def read_llama_folder(folder: Path) -> dict[str, torch.Tensor]:
    """Every tensor of a Hugging Face model folder (safetensors or ``pytorch_model*.bin`` shards)."""
    folder = Path(folder)
    shards = sorted(folder.glob("*.safetensors"))
    state: dict[str, torch.Tensor] = {}
    if shards:
        from safetensors.torch import load_file

        for shard in shards:
            state.update(load_file(str(shard)))
        return state
    shards = sorted(folder.glob("pytorch_model*.bin"))
    if not shards:
        raise ConfigError(f"no weight files (*.safetensors / pytorch_model*.bin) in {str(folder)!r}: check model.llm.path")
    for shard in shards:
        state.update(torch.load(shard, map_location="cpu", weights_only=True))
    return state


def load_llama_folder(model: nn.Module, folder: Path, strict: bool = True) -> LoadReport:
    return llama_state_to_model(read_llama_folder(folder), model, strict)


# --- released LAD-Drive checkpoint ------------------------------------------------------------------------

# Prefix map (upstream → ours), applied first; then the inner renames below.
UPSTREAM_PREFIXES = (
    ("Qformer.bert.", "qformer.qformer."),
    ("query_tokens", "qformer.query_tokens"),
    ("ln_vision.", "qformer.ln_vision."),
    ("llm_proj.", "qformer.llm_proj."),
    ("command_predictor.", "action_decoder.lateral."),
    ("llm_to_diff.", "diffusion_decoder.bottleneck.net."),
    ("ego_status_fc.", "diffusion_decoder.state_intent.net."),
    ("plan_anchor_encoder.", "diffusion_decoder.anchor_encoder.mlp."),
    ("time_mlp.", "diffusion_decoder.time_embedding.net."),
    ("diff_decoder.layers.", "diffusion_decoder.layers."),
)
UPSTREAM_INNER = (
    (".attention.self.", ".attention.attention."),       # LAVIS BERT → transformers InstructBLIP Q-Former
    (".crossattention.self.", ".crossattention.attention."),
    ("embeddings.LayerNorm.", "embeddings.layernorm."),
    (".cross_plan_attention.", ".context_attention."),
    (".cross_ego_attention.", ".state_intent_attention."),
    (".time_modulation.scale_shift_mlp.", ".time_film.net."),
    (".task_decoder.plan_cls_branch.", ".confidence_head.net."),
    (".task_decoder.plan_reg_branch.", ".offset_head.net."),
)
UPSTREAM_IGNORED = (
    ("visual_encoder.", "frozen encoder entries the save filter missed (BatchNorm buffers, aliased ResNet); "
                        "the encoder loads from the LMDrive file"),
    ("Qformer.bert.embeddings.position_ids", "position-id buffer, recomputed"),
)
# Parts of our model the released file never holds (frozen, or rebuilt from other files).
NOT_IN_UPSTREAM = ("vision_encoder.", "llm.", "anchors", "normaliser.")


def upstream_key(key: str) -> str | None:
    """Our name for an upstream ``model`` dict key; ``None`` if the key is not mapped."""
    for old, new in UPSTREAM_PREFIXES:
        if key.startswith(old):
            key = new + key[len(old):]
            for inner_old, inner_new in UPSTREAM_INNER:
                key = key.replace(inner_old, inner_new)
            return key
    return None


def load_upstream_lad_drive(model: nn.Module, source, strict: bool = True) -> LoadReport:
    """Released ``checkpoint_<epoch>.pth`` (``model`` dict of trainable params) → our Q-Former, projection, action
    decoder and diffusion decoder. Evaluate it with ``model.diffusion.upstream_parity=true`` (its forward)."""
    report = LoadReport()
    mapped: dict[str, torch.Tensor] = {}
    for key, value in read_state_dict(source, "model").items():
        reason = next((why for prefix, why in UPSTREAM_IGNORED if key.startswith(prefix)), None)
        if reason is not None:
            report.ignored.setdefault(reason, []).append(key)
            continue
        ours = upstream_key(key)
        if ours is None:
            report.unexpected.append(key)
        else:
            mapped[ours] = value
    load_into(model, mapped, report, strict, "released LAD-Drive checkpoint", scope=NOT_IN_UPSTREAM)
    return report


# --- LMDrive's instruction-finetuned checkpoint (model.init_from) -----------------------------------------------

# What LAD-Drive initialises from LMDrive (paper §IV-B: "initialize the AD-MLLM using the official LMDrive
# checkpoint"): the modules both models share, under LMDrive's names (Blip2VicunaDrive; the released LAD-Drive file
# uses the same ones, so UPSTREAM_PREFIXES maps them).
LMDRIVE_SHARED = ("Qformer.bert.", "query_tokens", "ln_vision.", "llm_proj.")
LMDRIVE_SKIPPED = (
    ("visual_encoder.", "vision encoder: loads from model.vision_encoder.checkpoint"),
    ("llm_model.", "frozen LLM: loads from model.llm.path"),
    ("Qformer.bert.embeddings.position_ids", "position-id buffer, recomputed"),
    ("Qformer.cls.", "Q-Former language-model head, unused"),
    ("waypoints_predictor.", "LMDrive's regression heads (its waypoint frame); LAD-Drive's heads start fresh"),
    ("end_predictor.", "LMDrive's regression heads (its waypoint frame); LAD-Drive's heads start fresh"),
)
# Our modules that LMDrive's file must fill completely.
LMDRIVE_TARGETS = ("qformer",)


def lmdrive_key(key: str) -> tuple[str | None, str | None]:
    """(our name, None) for a key LAD-Drive takes from LMDrive, else (None, why it is skipped)."""
    reason = next((why for prefix, why in LMDRIVE_SKIPPED if key.startswith(prefix)), None)
    if reason is not None:
        return None, reason
    if key.startswith(LMDRIVE_SHARED):
        return upstream_key(key), None
    return None, "not a module LAD-Drive shares with LMDrive"


def load_lmdrive_checkpoint(model: nn.Module, source) -> LoadReport:
    """LMDrive's instruction-finetuned checkpoint (``{"model": ...}`` as LAVIS saves it, or a bare state dict) →
    ``ln_vision``, ``query_tokens``, the Q-Former and ``llm_proj``. Strict on what it maps: every tensor of those
    modules must come from the file with the model's shape (a paper-sized model: BERT-base Q-Former, vocabulary
    32001, 4096-d projection), or a ConfigError lists what is missing / mismatched; everything else in the file is
    skipped and listed in ``report.ignored`` by reason."""
    report = LoadReport()
    mapped: dict[str, torch.Tensor] = {}
    for key, value in read_state_dict(source, "model", "model.init_from").items():
        ours, reason = lmdrive_key(key)
        if ours is None:
            report.ignored.setdefault(reason, []).append(key)
        else:
            mapped[ours] = value
    scope = tuple(sorted({k.split(".")[0] for k in model.state_dict()} - set(LMDRIVE_TARGETS)))
    load_into(model, mapped, report, True, "LMDrive checkpoint (model.init_from)", scope=scope)
    return report


def apply_init_from(model: nn.Module, model_cfg) -> LoadReport | None:
    """``model.init_from`` (None: nothing to do) into a freshly built model; a resumed run restores its own weights
    instead, so training calls this only when it starts from scratch."""
    path = model_cfg.get("init_from") if hasattr(model_cfg, "get") else None
    if not path:
        return None
    return load_lmdrive_checkpoint(model, path)


# --- manifests -----------------------------------------------------------------------------------------------

MANIFEST_DIR = Path(__file__).resolve().parent / "manifests"


def read_manifest(name: str) -> list[tuple[str, tuple[int, ...]]]:
    """(key, shape) rows of ``manifests/<name>.tsv`` in state-dict order."""
    rows = []
    with open(MANIFEST_DIR / f"{name}.tsv", encoding="utf-8") as fh:
        for line in fh:
            if line.strip() and not line.startswith("#"):
                key, shape = line.rstrip("\n").split("\t")
                rows.append((key, tuple(json.loads(shape))))
    return rows
