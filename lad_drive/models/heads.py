"""Heads on the per-frame LLM readout: the action decoder (p̂ over the six lateral meta-actions, optional
longitudinal head) and LMDrive's regression heads (the Table-3 baseline)."""

from __future__ import annotations

import torch
from torch import nn

from lad_drive.constants import NUM_LATERAL_ACTIONS, NUM_LONGITUDINAL_ACTIONS, NUM_WAYPOINTS


def two_layer_mlp(in_dim: int, hidden: int, out_dim: int) -> nn.Sequential:
    """Linear → ReLU → Linear: the FFN shape of every LMDrive/LAD-Drive head (keys ``.0`` and ``.2``)."""
    return nn.Sequential(nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, out_dim))


class ActionDecoder(nn.Module):
    """FFN → logits over the lateral actions (index order of ``lad_drive.constants``) and optionally longitudinal."""

    def __init__(self, cfg, in_dim: int):
        super().__init__()
        hidden = int(cfg.hidden_dim or in_dim)
        self.lateral = two_layer_mlp(in_dim, hidden, NUM_LATERAL_ACTIONS)
        self.longitudinal = two_layer_mlp(in_dim, hidden, NUM_LONGITUDINAL_ACTIONS) if cfg.longitudinal else None

    def forward(self, readout: torch.Tensor) -> dict[str, torch.Tensor]:
        out = {"lateral_logits": self.lateral(readout)}
        if self.longitudinal is not None:
            out["longitudinal_logits"] = self.longitudinal(readout)
        return out


class RegressionHeads(nn.Module):
    """LMDrive's heads: 5 waypoints (ego frame here) and the end-of-instruction flag."""

    def __init__(self, cfg, in_dim: int):
        super().__init__()
        hidden = int(cfg.hidden_dim or in_dim)
        self.waypoints = two_layer_mlp(in_dim, hidden, NUM_WAYPOINTS * 2)
        self.end = two_layer_mlp(in_dim, hidden, 2)

    def forward(self, readout: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"waypoints": self.waypoints(readout).view(*readout.shape[:-1], NUM_WAYPOINTS, 2),
                "end_logits": self.end(readout)}
