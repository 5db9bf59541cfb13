"""Perception pretraining of the vision encoder (LMDrive's first stage) for users without LMDrive's weights.

The encoder learns from four privileged targets of every frame: a BEV occupancy grid of the other agents
(rasterised from the clip's ``actors`` boxes), the expert waypoints, the state of the affecting traffic light
(``light_state``, as LMDrive's encoder pretraining) and how far ahead the next junction is (``junction_distance``
in bins, LMDrive's ``is_junction`` made graded): the frozen encoder must tell "a manoeuvre is near" for the action
decoder to time its meta-action. A small query decoder reads them out of the encoder tokens; only the encoder is
kept. The embedded default runs this before instruction finetuning and then freezes the encoder, as the paper does.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
import torch.nn.functional as F
from omegaconf import DictConfig, OmegaConf
from torch import nn

from lad_drive.constants import NUM_WAYPOINTS
from lad_drive.data.frames import grid_centres
from lad_drive.errors import ConfigError
from lad_drive.training.optim import build_optimizer, build_scheduler, parameter_groups

NUM_LIGHT_CLASSES = 4  # none/unknown, red, yellow, green  (= light_state + 1)


class PerceptionTargets:
    """Clip -> ``bev_occupancy`` float [T, G, G] and ``light_state`` long [T] (picklable: runs in workers).

    Cell (i, j) covers x (forward) row i from ``range_lo[0]`` and y (left) column j from ``range_lo[1]``; a cell is
    occupied when its centre lies inside an actor's oriented box or the actor's centre falls into it.
    """

    def __init__(self, range_lo: Sequence[float], range_hi: Sequence[float], cells: int,
                 junction_bins_m: Sequence[float] = ()):
        self.junction_edges = np.asarray(junction_bins_m, dtype=np.float64)
        self.lo = np.asarray(range_lo, dtype=np.float64)
        self.hi = np.asarray(range_hi, dtype=np.float64)
        self.cells = int(cells)
        if self.cells < 1 or np.any(self.hi <= self.lo):
            raise ConfigError("pretrain.bev: need cells >= 1 and range_hi > range_lo")
        self.size = (self.hi - self.lo) / self.cells
        self.centres = grid_centres(self.lo, self.hi, self.cells)  # [G,G,2]

    def occupancy(self, actors: np.ndarray) -> np.ndarray:
        grid = np.zeros((self.cells, self.cells), dtype=np.float32)
        actors = np.asarray(actors, dtype=np.float64).reshape(-1, 7)
        for x, y, yaw, length, width, _speed, _kind in actors:
            d = self.centres - np.array([x, y])
            c, s = np.cos(yaw), np.sin(yaw)
            along, across = d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c
            grid[(np.abs(along) <= length / 2) & (np.abs(across) <= width / 2)] = 1.0
            idx = np.floor((np.array([x, y]) - self.lo) / self.size).astype(int)
            if np.all(idx >= 0) and np.all(idx < self.cells):
                grid[idx[0], idx[1]] = 1.0
        return grid

    def __call__(self, clip: Mapping[str, Any], num_frames: int) -> dict[str, torch.Tensor]:
        actors = clip.get("actors") or [np.zeros((0, 7), np.float32)] * num_frames
        occ = np.stack([self.occupancy(a) for a in list(actors)[:num_frames]])
        light = np.asarray(clip.get("light_state", np.full(num_frames, -1))[:num_frames], dtype=np.int64)
        distance = np.asarray(clip.get("junction_distance", np.full(num_frames, np.nan))[:num_frames], np.float64)
        junction = np.where(np.isnan(distance), -1, np.digitize(distance, self.junction_edges)).astype(np.int64)
        return {"bev_occupancy": torch.from_numpy(occ), "light_state": torch.from_numpy(light),
                "junction_bin": torch.from_numpy(junction)}


class PerceptionHeads(nn.Module):
    """Learned queries (G² BEV cells, 5 waypoints, [1 heading], 1 light, 1 junction) cross-attend to the encoder
    tokens."""

    def __init__(self, embed_dim: int, cells: int, num_heads: int, ffn_dim: int, init_std: float,
                 junction_classes: int, heading: bool = False):
        super().__init__()
        self.cells = cells
        self.has_heading = bool(heading)
        self.num_queries = cells * cells + NUM_WAYPOINTS + int(self.has_heading) + 2
        self.queries = nn.Parameter(torch.randn(self.num_queries, embed_dim) * init_std)
        self.decoder = nn.TransformerDecoderLayer(embed_dim, num_heads, ffn_dim, dropout=0.0, batch_first=True,
                                                  norm_first=True)
        self.occupancy = nn.Linear(embed_dim, 1)
        self.waypoint = nn.Linear(embed_dim, 2)
        self.light = nn.Linear(embed_dim, NUM_LIGHT_CLASSES)
        self.junction = nn.Linear(embed_dim, junction_classes)
        # The yaw augmentation's angle (the car turned from the expert's heading): what model.heading_head reads.
        self.heading = nn.Linear(embed_dim, 1) if self.has_heading else None

    def forward(self, tokens: torch.Tensor) -> dict[str, torch.Tensor]:
        q = self.decoder(self.queries.expand(tokens.shape[0], -1, -1).to(tokens.dtype), tokens)
        g2 = self.cells * self.cells
        return {
            "occupancy": self.occupancy(q[:, :g2]).squeeze(-1).view(-1, self.cells, self.cells),
            "waypoints": self.waypoint(q[:, g2 : g2 + NUM_WAYPOINTS]),
            **({"heading": self.heading(q[:, -3]).squeeze(-1)} if self.heading is not None else {}),
            "light": self.light(q[:, -2]),
            "junction": self.junction(q[:, -1]),
        }


def select_frames(frame_mask: torch.Tensor, per_clip: int) -> torch.Tensor:
    """Boolean [B,T]: up to ``per_clip`` evenly spaced valid frames of every clip (bounds the encoder cost)."""
    chosen = torch.zeros_like(frame_mask)
    for b in range(frame_mask.shape[0]):
        valid = frame_mask[b].nonzero().flatten()
        if len(valid) == 0:
            continue
        picks = torch.linspace(0, len(valid) - 1, min(per_clip, len(valid))).round().long()
        chosen[b, valid[picks]] = True
    return chosen


class EncoderPretrainSystem(pl.LightningModule):
    """Vision encoder + perception heads; the encoder's weights are the product."""

    def __init__(self, encoder_cfg: Mapping[str, Any], pretrain_cfg: Mapping[str, Any]):
        super().__init__()
        from lad_drive.models.vision import build_vision_encoder

        self.save_hyperparameters({"encoder_cfg": dict(encoder_cfg), "pretrain_cfg": dict(pretrain_cfg)})
        cfg = OmegaConf.create(dict(pretrain_cfg))
        self.cfg = cfg
        self.encoder = build_vision_encoder(OmegaConf.create(dict(encoder_cfg)))
        self.heads = PerceptionHeads(int(self.encoder.embed_dim), int(cfg.bev.cells), int(cfg.head.num_heads),
                                     int(cfg.head.ffn_dim), float(cfg.head.init_std),
                                     len(cfg.get("junction_bins_m", [])) + 1, bool(cfg.get("heading_target", False)))
        self.heading_scale = math.radians(float(cfg.get("heading_scale_deg", 8.0)))
        self.views = list(self.encoder.views)

    def _frame_inputs(self, features: Mapping[str, torch.Tensor], chosen: torch.Tensor) -> dict[str, torch.Tensor]:
        flat = chosen.reshape(-1)
        inputs = {f"rgb_{v}": features[f"rgb_{v}"].flatten(0, 1)[flat] for v in self.views}
        inputs["lidar"] = features["lidar"].flatten(0, 1)[flat]
        inputs["lidar_num_points"] = features["lidar_num_points"].flatten(0, 1)[flat]
        inputs["speed"] = features["ego_status"][..., 0].flatten(0, 1)[flat]
        return inputs

    def losses(self, batch: Mapping[str, Any]) -> dict[str, torch.Tensor]:
        features, targets = batch["features"], batch["targets"]
        chosen = select_frames(features["frame_mask"], int(self.cfg.frames_per_clip))
        out = self.heads(self.encoder(self._frame_inputs(features, chosen)))
        flat = chosen.reshape(-1)
        occ = targets["bev_occupancy"].flatten(0, 1)[flat].float()
        wp = targets["waypoints"].flatten(0, 1)[flat].float()
        wp_mask = targets["waypoint_mask"].flatten(0, 1)[flat].float()[..., None]
        light = targets["light_state"].flatten(0, 1)[flat].clamp(min=-1) + 1
        w = self.cfg.loss_weights
        pos_weight = torch.tensor(float(self.cfg.occupancy_pos_weight), device=occ.device)
        l_occ = F.binary_cross_entropy_with_logits(out["occupancy"].float(), occ, pos_weight=pos_weight)
        l_wp = ((out["waypoints"].float() - wp).abs() * wp_mask).sum() / (wp_mask.sum() * 2).clamp(min=1)
        l_light = F.cross_entropy(out["light"].float(), light)
        junction = targets["junction_bin"].flatten(0, 1)[flat]
        known = junction >= 0
        l_junction = F.cross_entropy(out["junction"].float()[known], junction[known]) if known.any() \
            else out["junction"].sum() * 0
        pred_occ = out["occupancy"] > 0
        inter = (pred_occ & (occ > 0.5)).sum().float()
        union = (pred_occ | (occ > 0.5)).sum().float().clamp(min=1)
        terms = {"loss_occupancy": float(w.occupancy) * l_occ, "loss_waypoints": float(w.waypoints) * l_wp,
                 "loss_light": float(w.light) * l_light, "loss_junction": float(w.get("junction", 0.0)) * l_junction}
        extra_metrics = {}  # the heading error, when that target is on
        if self.heads.heading is not None:
            offset = targets["heading_offset"].flatten(0, 1)[flat].float()
            terms["loss_heading"] = float(w.get("heading", 0.0)) * F.smooth_l1_loss(
                out["heading"].float(), offset / self.heading_scale)
            extra_metrics["heading_error_deg"] = math.degrees(self.heading_scale) * (
                out["heading"].float() - offset / self.heading_scale).abs().mean().detach()
        junction_hit = (out["junction"].argmax(-1) == junction)[known].float()
        return {
            **terms,
            "loss": sum(terms.values()),
            "junction_accuracy": junction_hit.mean().detach() if known.any() else junction_hit.sum().detach(),
            "occupancy_iou": (inter / union).detach(),
            "light_accuracy": (out["light"].argmax(-1) == light).float().mean().detach(),
            **extra_metrics,
        }

    def training_step(self, batch, batch_idx):
        losses = self.losses(batch)
        n = int(batch["targets"]["waypoints"].shape[0])
        self.log_dict({f"pretrain/{k}": v.detach() for k, v in losses.items()}, on_step=True, on_epoch=True,
                      batch_size=n)
        return losses["loss"]

    def validation_step(self, batch, batch_idx):
        losses = self.losses(batch)
        n = int(batch["targets"]["waypoints"].shape[0])
        self.log_dict({f"pretrain_val/{k}": v.detach() for k, v in losses.items()}, on_epoch=True, batch_size=n,
                      sync_dist=True)

    def configure_optimizers(self):
        optim_cfg = self.cfg.optim
        optimizer = build_optimizer(parameter_groups(self, float(optim_cfg.weight_decay)), optim_cfg)
        steps = self.trainer.estimated_stepping_batches
        scheduler = build_scheduler(optimizer, optim_cfg, max(1, int(steps)))
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}


# Encoder keys that say how later stages use the weights, not how they were made.
_USE_KEYS = ("checkpoint", "frozen", "require_checkpoint")


def pretrain_recipe(cfg: DictConfig) -> dict:
    """What the pretrained weights depend on besides the shards: the pretraining config (less its output path),
    the encoder's architecture and the training augmentation its clips pass through. Saved with the encoder and part
    of the pipeline stage's fingerprint: it pretrains again when the config asks for another recipe."""
    pretrain = OmegaConf.to_container(cfg.pretrain, resolve=True)
    pretrain.pop("output", None)
    encoder = {k: v for k, v in OmegaConf.to_container(cfg.model.vision_encoder, resolve=True).items()
               if k not in _USE_KEYS}
    augment = OmegaConf.to_container(cfg.data.features.get("augment") or {}, resolve=True)
    return json.loads(json.dumps({"pretrain": pretrain, "encoder": encoder, "augment": augment}, default=str))


def pretrained_encoder_path(cfg: DictConfig) -> Path:
    return Path(str(cfg.pretrain.output))


def save_encoder(encoder: nn.Module, path: Path, metadata: Mapping[str, Any]) -> Path:
    """``{"state_dict", "metadata"}`` (plain tensors and containers: loads with ``weights_only=True``), atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save({"state_dict": {k: v.detach().cpu() for k, v in encoder.state_dict().items()},
                "metadata": dict(metadata)}, tmp)
    os.replace(tmp, path)
    return path


def pretrain_encoder(cfg: DictConfig) -> dict[str, Any]:
    """Train encoder + perception heads on the clip shards; write the encoder to ``pretrain.output``."""
    from hydra.utils import instantiate
    from lightning.pytorch.loggers import CSVLogger

    from lad_drive.data.datamodule import ClipDataModule
    from lad_drive.models.tokenizer import build_tokenizer
    from lad_drive.training.fit import known_lightning_warnings_silenced, quiet_lightning

    pcfg = cfg.pretrain
    if bool(pcfg.get("heading_target", False)):
        from lad_drive.data.yaw_rotation import require_rotated_windows

        require_rotated_windows(cfg.data.features, "pretrain.heading_target")
    pl.seed_everything(int(cfg.seed), workers=True, verbose=False)
    encoder_cfg = OmegaConf.to_container(cfg.model.vision_encoder, resolve=True)
    system = EncoderPretrainSystem(encoder_cfg, OmegaConf.to_container(pcfg, resolve=True))
    data_cfg = cfg.data.copy()
    OmegaConf.set_struct(data_cfg, False)
    data_cfg.batch_size = int(pcfg.batch_size)
    data_cfg.features_dir = None
    if pcfg.get("train_batches_per_epoch"):
        data_cfg.train_batches_per_epoch = int(pcfg.train_batches_per_epoch)
    tokenizer = build_tokenizer(cfg.model.tokenizer, cfg.model.llm)
    bev = pcfg.bev
    datamodule = ClipDataModule(data_cfg, tokenizer, seed=int(cfg.seed),
                                extra_targets=PerceptionTargets(bev.range_lo, bev.range_hi, bev.cells,
                                                                pcfg.get("junction_bins_m", [])))
    if int(pcfg.get("decoded_passes", 0)):
        from lad_drive.data.replay import DecodedReplay

        datamodule = DecodedReplay(datamodule, int(pcfg.decoded_passes), int(cfg.seed))
    run_dir = Path(str(cfg.paths.run_dir)) / "pretrain_encoder"
    # Validate once, after the last epoch (the finetuning trainer's check_val_every_n_epoch can exceed
    # pretrain.epochs, which left the encoder's metrics empty): they travel in the encoder's metadata.
    quiet_lightning()
    trainer = instantiate(cfg.trainer, default_root_dir=str(run_dir), max_epochs=int(pcfg.epochs),
                          check_val_every_n_epoch=max(1, int(pcfg.epochs)),
                          logger=CSVLogger(save_dir=str(run_dir), name="csv", version=""),
                          enable_checkpointing=False, callbacks=[])
    with known_lightning_warnings_silenced():
        trainer.fit(system, datamodule=datamodule)
    metrics = {k: round(float(v), 4) for k, v in trainer.callback_metrics.items()
               if k.startswith("pretrain_val/") and torch.is_tensor(v)}
    out = save_encoder(system.encoder, pretrained_encoder_path(cfg),
                       {"metrics": metrics, "encoder": encoder_cfg, "recipe": pretrain_recipe(cfg)})
    return {"checkpoint": str(out), "metrics": metrics}
