"""LMDrive's vision encoder (``memfuser_baseline_e1d3_return_feature``): five cameras + LiDAR + speed → 106×256.

Built so that LMDrive's released ``vision-encoder-r50.pth.tar`` (``state_dict``) loads with ``strict=True``: module
names and shapes follow ``shared/reference/manifests/lmdrive_vision_encoder_r50.tsv``. Like upstream, the ResNet-50d
is registered twice (``rgb_backbone`` and ``rgb_patch_embed.backbone`` are the same module), so both prefixes are
in the state dict; :func:`lad_drive.models.checkpoints.load_lmdrive_vision_encoder` handles files holding either.
The pretraining heads (waypoint GRU, traffic, light, stop sign) are kept so the file loads strictly; feature mode
never calls them. Nothing here calls ``.cuda()``: the module is built on whatever device the caller chooses.

Inputs arrive in the project ego frame and are converted with :func:`lad_drive.data.frames.ego_lidar_to_memfuser`.
"""

from __future__ import annotations

import math

import numpy as np
import timm
import torch
import torch.nn.functional as F
from torch import nn

from lad_drive.data.frames import ego_lidar_to_memfuser
from lad_drive.models.vision.pillars import PillarFeatureNet


def conv_bn_block(in_ch: int, out_ch: int, kernel: int, stride: int, padding: int, bn_eps: float, bn_momentum: float,
                  transpose: bool = False) -> list[nn.Module]:
    """[Conv (no bias) → ReLU → BatchNorm]: the unit of LMDrive's LiDAR ``ConvBackbone`` (keys ``.0`` and ``.2``)."""
    conv_cls = nn.ConvTranspose2d if transpose else nn.Conv2d
    return [conv_cls(in_ch, out_ch, kernel, stride, padding, bias=False), nn.ReLU(),
            nn.BatchNorm2d(out_ch, eps=bn_eps, momentum=bn_momentum)]


class LidarConvBackbone(nn.Module):
    """Three strided stages, each upsampled back to the first stage's resolution and concatenated (3 × width)."""

    def __init__(self, cfg, in_ch: int, bn_eps: float, bn_momentum: float):
        super().__init__()
        (w1, n1), (w2, n2), (w3, n3) = [(int(w), int(n)) for w, n in cfg.stages]
        up = int(cfg.upsample_width)

        def stage(cin: int, width: int, depth: int) -> nn.Sequential:
            layers = conv_bn_block(cin, width, 3, 2, 1, bn_eps, bn_momentum)
            for _ in range(depth - 1):
                layers += conv_bn_block(width, width, 3, 1, 1, bn_eps, bn_momentum)
            return nn.Sequential(*layers)

        self.conv1, self.conv2, self.conv3 = stage(in_ch, w1, n1), stage(w1, w2, n2), stage(w2, w3, n3)
        self.upconv1 = nn.Sequential(*conv_bn_block(w1, up, 1, 1, 0, bn_eps, bn_momentum, transpose=True))
        self.upconv2 = nn.Sequential(*conv_bn_block(w2, up, 4, 2, 1, bn_eps, bn_momentum, transpose=True))
        self.upconv3 = nn.Sequential(*conv_bn_block(w3, up, 4, 4, 0, bn_eps, bn_momentum, transpose=True))
        self.output = nn.Sequential(*conv_bn_block(3 * up, 3 * up, 3, 1, 1, bn_eps, bn_momentum))
        self.out_channels = 3 * up

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x1 = self.conv1(x)
        x2 = self.conv2(x1)
        x3 = self.conv3(x2)
        return self.output(torch.cat([self.upconv1(x1), self.upconv2(x2), self.upconv3(x3)], dim=1))


class LidarBackbone(nn.Module):
    """PointPillars → conv backbone → 2×2 stride-2 reduction to ``embed_dim`` channels."""

    def __init__(self, cfg, embed_dim: int):
        super().__init__()
        bn_eps, bn_momentum = float(cfg.bn_eps), float(cfg.bn_momentum)
        self.point_pillar_net = PillarFeatureNet(cfg.pillars, bn_eps, bn_momentum)
        self.backbone = LidarConvBackbone(cfg, self.point_pillar_net.widths[-1], bn_eps, bn_momentum)
        self.reduce_size = nn.Conv2d(self.backbone.out_channels, embed_dim, 2, 2)

    def forward(self, points: torch.Tensor, num_points: torch.Tensor) -> torch.Tensor:
        return self.reduce_size(self.backbone(self.point_pillar_net(points, num_points)))


class HybridPatchEmbed(nn.Module):
    """CNN feature map → 1×1 projection to tokens. ``backbone`` is shared with the encoder's ``rgb_backbone``."""

    def __init__(self, backbone: nn.Module, feature_dim: int, embed_dim: int):
        super().__init__()
        self.backbone = backbone
        self.proj = nn.Conv2d(feature_dim, embed_dim, 1)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.proj(self.backbone(image)[-1])


class WaypointGRU(nn.Module):
    """Pretraining waypoint head (kept for strict loading; feature mode does not use it)."""

    def __init__(self, embed_dim: int, hidden: int):
        super().__init__()
        self.gru = nn.GRU(embed_dim, hidden, batch_first=True)
        self.encoder = nn.Linear(2, hidden)
        self.decoder = nn.Linear(hidden, 2)

    def forward(self, tokens: torch.Tensor, target_point: torch.Tensor) -> torch.Tensor:
        out, _ = self.gru(tokens, self.encoder(target_point)[None])
        return torch.cumsum(self.decoder(out), dim=1)


def sine_position_2d(rows: int, cols: int, dim: int, temperature: float, device, dtype) -> torch.Tensor:
    """DETR-style fixed 2-D sine embedding [dim, rows, cols] (half the channels per axis)."""
    half = dim // 2
    freq = temperature ** (2 * (torch.arange(half, device=device) // 2) / half)
    y = (torch.arange(rows, device=device, dtype=torch.float32) + 1) / rows * 2 * math.pi
    x = (torch.arange(cols, device=device, dtype=torch.float32) + 1) / cols * 2 * math.pi
    py, px = y[:, None] / freq, x[:, None] / freq
    py = torch.stack([py[:, 0::2].sin(), py[:, 1::2].cos()], dim=2).flatten(1)
    px = torch.stack([px[:, 0::2].sin(), px[:, 1::2].cos()], dim=2).flatten(1)
    pos = torch.cat([py[:, None, :].expand(rows, cols, half), px[None, :, :].expand(rows, cols, half)], dim=-1)
    return pos.permute(2, 0, 1).to(dtype)


class LMDriveVisionEncoder(nn.Module):
    """memfuser in feature mode: camera tokens form the memory, LiDAR BEV cells + 6 learned queries the queries."""

    def __init__(self, cfg):
        super().__init__()
        d = int(cfg.embed_dim)
        self.views = list(cfg.views)
        self.embed_dim = d
        self.bev_crop = (int(cfg.bev_crop[0]), int(cfg.bev_crop[1]))
        self.bev_pool = int(cfg.bev_pool)
        self.num_queries = int(cfg.num_queries)
        self.pos_temperature = float(cfg.position_temperature)
        self.num_tokens = self.bev_pool**2 + self.num_queries
        self.rgb_backbone = timm.create_model(cfg.rgb_backbone, pretrained=False, features_only=True,
                                              out_indices=[int(cfg.rgb_feature_index)])
        feature_dim = self.rgb_backbone.feature_info.channels()[-1]
        self.rgb_patch_embed = HybridPatchEmbed(self.rgb_backbone, feature_dim, d)
        self.lidar_backbone = LidarBackbone(cfg.lidar, d)
        self.global_embed = nn.Parameter(torch.zeros(1, d, len(self.views) + 1))
        self.view_embed = nn.Parameter(torch.zeros(1, d, len(self.views), 1))
        self.query_pos_embed = nn.Parameter(torch.zeros(1, d, self.num_queries))
        self.query_embed = nn.Parameter(torch.zeros(self.num_queries, 1, d))
        layer_kwargs = dict(d_model=d, nhead=int(cfg.num_heads), dim_feedforward=int(cfg.ffn_dim),
                            dropout=float(cfg.dropout))
        self.encoder = nn.TransformerEncoder(nn.TransformerEncoderLayer(**layer_kwargs), int(cfg.encoder_layers),
                                             enable_nested_tensor=False)
        self.decoder = nn.TransformerDecoder(nn.TransformerDecoderLayer(**layer_kwargs), int(cfg.decoder_layers),
                                             norm=nn.LayerNorm(d))
        self.velocity_fc = nn.Linear(1, d)
        self.waypoints_generator = WaypointGRU(d, int(cfg.waypoint_gru_hidden))
        self.traffic_light_pred_head = nn.Linear(d, 2)
        self.stop_sign_head = nn.Linear(d, 2)
        self.traffic_pred_head = nn.Sequential(nn.Linear(d + int(cfg.traffic_head_extra), int(cfg.traffic_head_hidden)),
                                               nn.ReLU(), nn.Linear(int(cfg.traffic_head_hidden), 8))
        # The frame change is linear: take its matrix from the shared conversion function, applied to a basis.
        self.register_buffer("ego_to_memfuser", torch.from_numpy(ego_lidar_to_memfuser(np.eye(4))).float(),
                             persistent=False)

    def _camera_tokens(self, features: dict[str, torch.Tensor]) -> torch.Tensor:
        tokens = []
        for v, view in enumerate(self.views):
            fmap = self.rgb_patch_embed(features[f"rgb_{view}"])  # [F, d, h, w]
            _, _, h, w = fmap.shape
            pos = sine_position_2d(h, w, self.embed_dim, self.pos_temperature, fmap.device, fmap.dtype)
            spatial = fmap + pos[None] + self.view_embed[:, :, v : v + 1]
            global_token = fmap.mean(dim=(2, 3), keepdim=True)[..., 0] + self.global_embed[:, :, v : v + 1]
            tokens.append(torch.cat([spatial.flatten(2), global_token], dim=2))
        return torch.cat(tokens, dim=2).permute(2, 0, 1)  # [S, F, d]

    def forward(self, features: dict[str, torch.Tensor]) -> torch.Tensor:
        """Frame-batched inputs (``rgb_*`` [F,3,H,W], ``lidar`` [F,P,4] ego frame, ``lidar_num_points`` [F],
        ``speed`` [F]) → tokens [F, 106, 256]."""
        memory = self.encoder(self._camera_tokens(features))
        points = features["lidar"] @ self.ego_to_memfuser.to(features["lidar"].dtype)
        bev = self.lidar_backbone(points, features["lidar_num_points"])
        r0, r1 = self.bev_crop
        bev = bev[:, :, r0:r1, r0:r1]
        frames, d, rows, cols = bev.shape
        bev_pos = sine_position_2d(rows, cols, d, self.pos_temperature, bev.device, bev.dtype)
        queries = torch.cat([(bev + bev_pos[None]).flatten(2),
                             self.query_embed.permute(1, 2, 0).expand(frames, -1, -1) + self.query_pos_embed], dim=2)
        queries = queries.permute(2, 0, 1) + self.velocity_fc(features["speed"][:, None].to(bev.dtype))[None]
        hs = self.decoder(queries, memory).permute(1, 2, 0)  # [F, d, rows*cols + Q]
        bev_out = F.adaptive_avg_pool2d(hs[:, :, : rows * cols].reshape(frames, d, rows, cols), self.bev_pool)
        return torch.cat([bev_out.flatten(2), hs[:, :, rows * cols :]], dim=2).transpose(1, 2)
