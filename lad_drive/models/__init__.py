"""Model components as plain nn.Modules: vision encoder, Q-Former, LLM wrapper, heads, diffusion decoder."""

from __future__ import annotations

import torch
from omegaconf import DictConfig, OmegaConf

from lad_drive.models.anchors import box_from_stats, load_anchors, placeholder_anchors
from lad_drive.models.lad_drive_model import LADDriveModel
from lad_drive.models.tokenizer import WordTokenizer, build_tokenizer, tokenizer_from_json_dict


def build_model(model_cfg, anchors=None, anchor_stats: dict | None = None, tokenizer=None) -> LADDriveModel:
    """Contract C3. ``model_cfg`` = the ``model`` config group; ``anchors`` [K, 5, 2] ego frame (tensor or array)
    with ``anchor_stats`` (the parsed ``anchor_stats.json``); ``tokenizer`` defaults to ``model.tokenizer``.

    Without anchors a deterministic placeholder fan is used (shape tests and parameter counts only). Build inside
    ``with torch.device("meta"):`` for a weightless skeleton (``lad-eval params``); the LLaMA tokenizer is then
    optional and ``model.tokenizer.vocab_size`` sizes the embeddings.
    """
    cfg = model_cfg if isinstance(model_cfg, DictConfig) else OmegaConf.create(model_cfg)
    on_meta = torch.empty(0).device.type == "meta"
    if tokenizer is None and not (on_meta and cfg.tokenizer.kind == "llama"):
        tokenizer = build_tokenizer(cfg.tokenizer, cfg.llm)
    if anchors is None:
        pa = cfg.diffusion.placeholder_anchors
        anchors = placeholder_anchors(int(cfg.diffusion.num_modes), float(pa.max_speed), float(pa.max_curvature))
    anchors = torch.as_tensor(anchors, dtype=torch.float32, device="cpu")
    box = box_from_stats(anchor_stats, anchors, float(cfg.diffusion.placeholder_anchors.box_margin))
    return LADDriveModel(cfg, anchors, box, tokenizer)


def model_from_checkpoint(hyperparameters: dict, state_dict: dict[str, torch.Tensor]) -> LADDriveModel:
    """Rebuild a model saved with :meth:`LADDriveModel.hyperparameters` and its ``state_dict`` (strict load)."""
    tokenizer = tokenizer_from_json_dict(hyperparameters["tokenizer"]) if hyperparameters.get("tokenizer") else None
    cfg = OmegaConf.create(hyperparameters["model_cfg"])
    anchors = state_dict.get("anchors")
    stats = None
    if "normaliser.low" in state_dict and not cfg.get("diffusion", {}).get("upstream_parity", False):
        stats = {"normalisation": {"low": state_dict["normaliser.low"].tolist(),
                                   "high": state_dict["normaliser.high"].tolist()}}
    model = build_model(cfg, anchors=anchors, anchor_stats=stats, tokenizer=tokenizer)
    model.load_state_dict(state_dict, strict=True)
    return model


__all__ = ["LADDriveModel", "WordTokenizer", "build_model", "load_anchors", "model_from_checkpoint",
           "tokenizer_from_json_dict"]
