"""RoadHead: the planned road ahead, read from the frame's vision tokens, as an input of the trajectory decoder.

Why (not in the paper; docs/model.md, "Road ahead"): at CPU scale the Q-Former and the LLM lose the scene, so the
decoder draws its path from p̂ and the ego status alone — on a road that bends it draws a straight line, because
nothing it reads says where the road goes (docs/results.md §11, trace ``tiny_1001_0002``). The shards carry the
planned route's centreline at fixed arc lengths ahead (``route_ahead``, ROUTE_AHEAD_M). This head learns those
points from the tokens, and its prediction (without gradient: a perception output the planner reads, not a latent
the trajectory loss could reshape) joins the ego status in the decoder's state vector c. It says where the road
goes; which way to take at a junction stays p̂'s (the head reads no instruction, so it cannot know).
"""

from __future__ import annotations

import torch
from torch import nn

from lad_drive.models.heading_head import TokenReadout


class RoadHead(TokenReadout):
    """[F, N, C] vision tokens → the route ahead [F, P, 2] (metres, in the frame the decoder draws in)."""

    def __init__(self, cfg, num_tokens: int, vision_dim: int, num_points: int):
        super().__init__("model.road_head", cfg, num_tokens, vision_dim, outputs=2 * int(num_points))
        self.num_points = int(num_points)
        self.scale = float(cfg.scale_m)  # points are regressed as p / scale (order 1 within 20 m)

    @property
    def num_features(self) -> int:
        """Width of what the decoder reads (:meth:`decoder_input`)."""
        return 2 * self.num_points

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        """The route ahead [F, P, 2] in metres of every frame's tokens [F, N, C]."""
        return self.readout(tokens).view(-1, self.num_points, 2) * self.scale

    def decoder_input(self, tokens: torch.Tensor) -> torch.Tensor:
        """[F, 2P]: the predicted points / scale, without gradient — appended to the ego status."""
        with torch.no_grad():
            return self(tokens).flatten(1) / self.scale

    def loss(self, tokens: torch.Tensor, route: torch.Tensor) -> torch.Tensor:
        """Smooth-L1 of the points / scale against the frames' route ahead [F, P, 2] (NaN where the plan ends:
        those points carry no loss; 0 when no frame has a known point)."""
        pred = self(tokens) / self.scale
        known = torch.isfinite(route)
        if not bool(known.any()):
            return pred.sum() * 0.0
        return nn.functional.smooth_l1_loss(pred[known], route.float()[known] / self.scale)
