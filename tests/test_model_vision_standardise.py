"""``model.qformer.standardise_vision_tokens``: the frozen encoder's tokens are standardised per (token, channel)
over the training frames before the Q-Former — no parameters (the paper's counts stay), running statistics that
travel in the checkpoint and are used in eval mode (validation, the agent)."""

from __future__ import annotations

import torch
from omegaconf import OmegaConf

from lad_drive.config import CONF_DIR
from lad_drive.models import build_model


def _model(standardise: bool):
    cfg = OmegaConf.load(CONF_DIR / "model" / "tiny.yaml")
    cfg.qformer.standardise_vision_tokens = standardise
    torch.manual_seed(0)
    return build_model(cfg)


def test_standardising_adds_no_parameters_but_checkpointed_statistics():
    plain, standard = _model(False), _model(True)
    assert sum(p.numel() for p in plain.parameters()) == sum(p.numel() for p in standard.parameters())
    keys = set(standard.state_dict()) - set(plain.state_dict())
    assert {k.rsplit(".", 1)[-1] for k in keys} == {"running_mean", "running_var", "num_batches_tracked"}


def test_nearly_constant_tokens_become_unit_spread_features():
    """Tokens that differ between frames by 5 % of their size (what a barely pretrained encoder gives) reach the
    Q-Former's LayerNorm with unit spread per (token, channel); eval mode uses the running statistics."""
    q = _model(True).qformer
    n, c = q.vision_standardiser.num_features // 64, 64
    constant = torch.randn(1, n, c)
    tokens = constant + 0.05 * torch.randn(256, n, c)
    q.train()
    out = q.vision_standardiser(tokens.flatten(1)).view_as(tokens)
    assert torch.allclose(out.std(0), torch.ones(n, c), atol=0.05) and out.mean(0).abs().max() < 1e-4
    for _ in range(150):  # running statistics converge (momentum 0.1) to the frames' statistics
        q.vision_standardiser(tokens.flatten(1))
    q.eval()
    again = q.vision_standardiser(tokens.flatten(1)).view_as(tokens)
    assert torch.allclose(again.std(0), torch.ones(n, c), atol=0.1)
