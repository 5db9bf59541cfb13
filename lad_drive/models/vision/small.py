"""A small CPU vision encoder with the LMDrive encoder's interface (cameras + LiDAR BEV + speed → N × C tokens).

Each camera view is a small strided CNN pooled to a few tokens, the LiDAR goes through the same PointPillars net
as the paper encoder (smaller grid and widths), speed becomes one token, and one transformer layer mixes them.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from lad_drive.models.vision.pillars import PillarFeatureNet


class SmallVisionEncoder(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        c = int(cfg.embed_dim)
        self.embed_dim = c
        self.views = list(cfg.views)
        self.camera_grids = {view: int(cfg.camera_grids[view]) for view in self.views}
        self.lidar_grid = int(cfg.lidar_grid)
        stem = [int(w) for w in cfg.camera_widths]
        layers: list[nn.Module] = []
        cin = 3
        for width, (kernel, stride) in zip(stem, cfg.camera_kernels_strides):
            layers += [nn.Conv2d(cin, width, int(kernel), int(stride), int(kernel) // 2), nn.GELU()]
            cin = width
        layers.append(nn.Conv2d(cin, c, 1))
        self.camera_cnn = nn.Sequential(*layers)
        self.pillars = PillarFeatureNet(cfg.lidar.pillars, float(cfg.lidar.bn_eps), float(cfg.lidar.bn_momentum))
        pw = self.pillars.widths[-1]
        self.lidar_cnn = nn.Sequential(nn.Conv2d(pw, c, 3, 2, 1), nn.GELU(), nn.Conv2d(c, c, 3, 2, 1), nn.GELU())
        num_camera_tokens = sum(g * g for g in self.camera_grids.values())
        self.num_tokens = num_camera_tokens + self.lidar_grid**2 + 1
        self.camera_pos = nn.Parameter(torch.randn(num_camera_tokens, c) * float(cfg.init_std))
        self.lidar_pos = nn.Parameter(torch.randn(self.lidar_grid**2, c) * float(cfg.init_std))
        self.speed_fc = nn.Linear(1, c)
        self.mixer = nn.TransformerEncoderLayer(c, int(cfg.num_heads), int(cfg.ffn_dim), float(cfg.dropout),
                                                batch_first=True, norm_first=True)
        self.norm = nn.LayerNorm(c)

    def forward(self, features: dict[str, torch.Tensor]) -> torch.Tensor:
        """Frame-batched ``rgb_*`` [F,3,H,W], ``lidar`` [F,P,4] (ego frame), ``lidar_num_points`` [F], ``speed`` [F]."""
        cams = [F.adaptive_avg_pool2d(self.camera_cnn(features[f"rgb_{v}"]), self.camera_grids[v]).flatten(2)
                for v in self.views]
        cam_tokens = torch.cat(cams, dim=2).transpose(1, 2) + self.camera_pos
        bev = self.lidar_cnn(self.pillars(features["lidar"], features["lidar_num_points"]))
        lidar_tokens = F.adaptive_avg_pool2d(bev, self.lidar_grid).flatten(2).transpose(1, 2) + self.lidar_pos
        speed_token = self.speed_fc(features["speed"][:, None].to(cam_tokens.dtype))[:, None]
        return self.norm(self.mixer(torch.cat([cam_tokens, lidar_tokens, speed_token], dim=1)))
