"""DrivableHead: the drivable area around the car, read from the frame's vision tokens, as a filter of the modes.

Why (not in the paper; docs/model.md, "Drivable area"): leaving the road is the closed loop's first infraction
(docs/results.md §11), yet the decoder's 20 modes usually include one that stays on it — driving the best
of them scores 68 DS where the model's own choice scores 47, and keeping the highest-scored mode whose waypoints all
lie on the road (the world's map as the filter) scores 62 (§13). The LiDAR sees the road's edges exactly, so
perception can supply that map: this head learns the embedded world's drivable-area grid (``road_bev``, ROAD_BEV_*)
from the tokens, and at inference a mode with a waypoint on a cell the head calls off-road loses its score. Which
mode is wanted stays the decoder's (and p̂'s) call; the head only says where the car cannot go.
"""

from __future__ import annotations

import torch
from torch import nn

from lad_drive.constants import ROAD_BEV_CELLS, ROAD_BEV_HI, ROAD_BEV_LO
from lad_drive.models.heading_head import TokenReadout


class DrivableHead(TokenReadout):
    """[F, N, C] vision tokens → drivable-area logits [F, ROAD_BEV_CELLS, ROAD_BEV_CELLS] (row = x forward,
    column = y left, ROAD_BEV_LO … ROAD_BEV_HI in the ego frame of the car the tokens see)."""

    def __init__(self, cfg, num_tokens: int, vision_dim: int):
        super().__init__("model.drivable_head", cfg, num_tokens, vision_dim, outputs=ROAD_BEV_CELLS**2)
        self.filter_modes = bool(cfg.filter_modes)
        self.threshold = float(cfg.threshold)  # a waypoint's cell is off-road below this probability
        # Grid cells the head has learnt from: 0 means it never saw a grid (data without road_bev, e.g. the data
        # tools' generator), and such a head vetoes nothing.
        self.register_buffer("cells_seen", torch.zeros((), dtype=torch.float64))
        self.register_buffer("lo", torch.tensor(ROAD_BEV_LO), persistent=False)
        self.register_buffer("cell", (torch.tensor(ROAD_BEV_HI) - torch.tensor(ROAD_BEV_LO)) / ROAD_BEV_CELLS,
                             persistent=False)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        return self.readout(tokens).view(-1, ROAD_BEV_CELLS, ROAD_BEV_CELLS)

    def loss(self, tokens: torch.Tensor, road: torch.Tensor) -> torch.Tensor:
        """Binary cross-entropy against the frames' grids [F, C, C] (1 = road; NaN cells, where the grid is unknown
        or rotated out of view, carry no loss; 0 when none is known)."""
        logits = self(tokens)
        known = torch.isfinite(road)
        if self.training:
            self.cells_seen += known.sum()
        if not bool(known.any()):
            return logits.sum() * 0.0
        return nn.functional.binary_cross_entropy_with_logits(logits[known], road[known].float())

    def on_road(self, tokens: torch.Tensor, modes: torch.Tensor) -> torch.Tensor:
        """Bool [F, K]: every waypoint of mode k [F, K, W, 2] (ego frame) lies on a cell the head calls drivable;
        waypoints outside the grid count as drivable (the head cannot tell)."""
        probs = self(tokens).sigmoid()
        index = torch.floor((modes.float() - self.lo) / self.cell).long()
        inside = ((index >= 0) & (index < ROAD_BEV_CELLS)).all(-1)
        index = index.clamp(0, ROAD_BEV_CELLS - 1)
        frames = torch.arange(probs.shape[0], device=probs.device)[:, None, None].expand_as(index[..., 0])
        road = probs[frames, index[..., 0], index[..., 1]] >= self.threshold
        return (road | ~inside).all(-1)

    def filter(self, tokens: torch.Tensor, modes: torch.Tensor, scores: torch.Tensor) -> torch.Tensor:
        """The mode scores [F, K] with the modes that leave the road zeroed and the rest renormalised; a frame
        whose every mode leaves the road keeps its scores (the filter never leaves the car without a plan), and so
        does every frame when the head never learnt a grid."""
        if float(self.cells_seen) == 0.0:
            return scores
        keep = self.on_road(tokens, modes)
        keep = keep | ~keep.any(-1, keepdim=True)
        kept = scores * keep
        return kept / kept.sum(-1, keepdim=True).clamp(min=1e-12)
