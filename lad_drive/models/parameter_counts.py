"""Parameter counts per component, computed on a weightless ``meta``-device build (runs at paper size on a laptop)."""

from __future__ import annotations

import torch
from torch import nn

from lad_drive.models.heads import RegressionHeads

# Reference figures: paper Table 5 / upstream count of action + diffusion decoder at d = 512, LMDrive heads.
PAPER_DECODER_MILLIONS = 32.13
UPSTREAM_DECODER_PARAMETERS = 32_126_492
LMDRIVE_HEADS_PARAMETERS = 33_611_788


def count(module: nn.Module | None, trainable_only: bool = False) -> int:
    if module is None:
        return 0
    return sum(p.numel() for p in module.parameters() if p.requires_grad or not trainable_only)


def component_counts(model_cfg) -> dict:
    """Counts for ``vision_encoder``, ``qformer``, ``llm``, ``action_decoder``, ``diffusion_decoder`` and
    ``regression_heads`` (LMDrive heads on the same LLM width, built for comparison whatever ``model.kind`` is)."""
    from lad_drive.models import build_model

    with torch.device("meta"):
        model = build_model(model_cfg)
        regression = getattr(model, "regression_heads", None) or RegressionHeads(model_cfg.regression,
                                                                                model.llm.hidden_size)
    components = {
        "vision_encoder": count(model.vision_encoder),
        "qformer": count(model.qformer),
        "llm": count(model.llm),
        "action_decoder": count(model.action_decoder),
        "diffusion_decoder": count(getattr(model, "diffusion_decoder", None)),
        "regression_heads": count(regression),
    }
    decoder = components["action_decoder"] + components["diffusion_decoder"]
    return {
        "model": str(model_cfg.name),
        "kind": str(model_cfg.kind),
        "components": components,
        "trainable": count(model, trainable_only=True),
        "total": count(model),
        "action_plus_diffusion_decoder": decoder,
        "action_plus_diffusion_decoder_millions": round(decoder / 1e6, 2),
        "regression_heads_millions": round(components["regression_heads"] / 1e6, 2),
        "reference": {
            "paper_decoder_millions": PAPER_DECODER_MILLIONS,
            "upstream_decoder_parameters": UPSTREAM_DECODER_PARAMETERS,
            "lmdrive_heads_parameters": LMDRIVE_HEADS_PARAMETERS,
        },
    }
