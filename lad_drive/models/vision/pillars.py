"""PointPillars feature net with a scatter-max written in plain torch ops (no torch_scatter).

Points of every frame are binned into a BEV grid; each point gets 9 features (x, y, z, intensity, offset to its
pillar's point mean, offset to its pillar's centre), a shared PointNet lifts them, and the pillar feature is the
max over its points. The grid is given in whatever frame the caller's points are in (the memfuser frame for the
LMDrive encoder): rows index the first coordinate, columns the second.
"""

from __future__ import annotations

import torch
from torch import nn


def scatter_max(src: torch.Tensor, index: torch.Tensor, num_segments: int) -> torch.Tensor:
    """Row-wise max of ``src`` [P, C] per segment ``index`` [P]; empty segments are 0."""
    out = src.new_zeros((num_segments, src.shape[1]))
    return out.scatter_reduce(0, index[:, None].expand_as(src), src, reduce="amax", include_self=False)


def scatter_mean(src: torch.Tensor, index: torch.Tensor, num_segments: int) -> torch.Tensor:
    """Row-wise mean of ``src`` [P, C] per segment ``index`` [P]; empty segments are 0."""
    total = src.new_zeros((num_segments, src.shape[1])).index_add_(0, index, src)
    count = src.new_zeros((num_segments,)).index_add_(0, index, torch.ones_like(index, dtype=src.dtype))
    return total / count.clamp(min=1)[:, None]


class PointNet(nn.Module):
    """[Linear → BatchNorm1d → ReLU] per width: the per-point network of the pillar encoder."""

    def __init__(self, num_input: int, widths: list[int], bn_eps: float, bn_momentum: float):
        super().__init__()
        layers: list[nn.Module] = []
        for width in widths:
            layers += [nn.Linear(num_input, width), nn.BatchNorm1d(width, eps=bn_eps, momentum=bn_momentum), nn.ReLU()]
            num_input = width
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class PillarFeatureNet(nn.Module):
    """Points [F, P, 4] (+ valid counts [F]) → BEV canvas [F, C, rows, cols]."""

    NUM_POINT_FEATURES = 9

    def __init__(self, cfg, bn_eps: float, bn_momentum: float):
        super().__init__()
        self.range_lo = (float(cfg.range_lo[0]), float(cfg.range_lo[1]))
        self.range_hi = (float(cfg.range_hi[0]), float(cfg.range_hi[1]))
        self.pixels_per_meter = float(cfg.pixels_per_meter)
        self.rows = round((self.range_hi[0] - self.range_lo[0]) * self.pixels_per_meter)
        self.cols = round((self.range_hi[1] - self.range_lo[1]) * self.pixels_per_meter)
        self.widths = list(cfg.point_features)
        self.point_net = PointNet(self.NUM_POINT_FEATURES, self.widths, bn_eps, bn_momentum)

    def forward(self, points: torch.Tensor, num_points: torch.Tensor) -> torch.Tensor:
        frames, max_points, _ = points.shape
        valid = torch.arange(max_points, device=points.device)[None, :] < num_points[:, None]
        cell = (points[..., :2] - points.new_tensor(self.range_lo)) * self.pixels_per_meter
        row, col = cell[..., 0].floor().long(), cell[..., 1].floor().long()
        valid &= (row >= 0) & (row < self.rows) & (col >= 0) & (col < self.cols)
        frame_index = torch.arange(frames, device=points.device)[:, None].expand(frames, max_points)
        pillar = (frame_index * self.rows + row) * self.cols + col
        pts, pillar, row, col = points[valid], pillar[valid], row[valid], col[valid]
        num_pillars = frames * self.rows * self.cols
        centre = torch.stack([row, col], dim=-1).to(pts.dtype) + 0.5
        centre = centre / self.pixels_per_meter + pts.new_tensor(self.range_lo)
        mean_xyz = scatter_mean(pts[:, :3], pillar, num_pillars)[pillar]
        feats = torch.cat([pts, pts[:, :3] - mean_xyz, pts[:, :2] - centre], dim=-1)
        pillar_feats = scatter_max(self.point_net(feats), pillar, num_pillars)
        return pillar_feats.view(frames, self.rows, self.cols, -1).permute(0, 3, 1, 2).contiguous()
