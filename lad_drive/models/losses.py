"""Losses: closest-anchor matching for the diffusion decoder, LMDrive's regression loss, meta-action CE.

Every function takes per-frame rows that are already restricted to valid frames and receives the waypoint mask, so
masked waypoints contribute nothing; weights come from ``model.loss`` (and λ_action per call, from the curriculum).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def closest_anchor(anchors: torch.Tensor, gt: torch.Tensor, waypoint_mask: torch.Tensor) -> torch.Tensor:
    """Index of the anchor [K, T, 2] nearest to each GT [N, T, 2]: argmin_k mean over valid t of ‖gt − a_k‖₂."""
    dist = (gt[:, None] - anchors[None]).norm(dim=-1)  # [N, K, T]
    weight = waypoint_mask[:, None].to(dist.dtype)
    return ((dist * weight).sum(-1) / weight.sum(-1).clamp(min=1)).argmin(dim=1)


def masked_l1(pred: torch.Tensor, gt: torch.Tensor, waypoint_mask: torch.Tensor) -> torch.Tensor:
    """Mean |pred − gt| over valid waypoints and both coordinates (0 when nothing is valid)."""
    weight = waypoint_mask[..., None].to(pred.dtype).expand_as(pred)
    return ((pred - gt).abs() * weight).sum() / weight.sum().clamp(min=1)


def focal_bce(logits: torch.Tensor, target: torch.Tensor, gamma: float, alpha: float) -> torch.Tensor:
    """Sigmoid focal loss (mean): down-weights the many easy negative modes."""
    p = logits.sigmoid()
    ce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    p_t = p * target + (1 - p) * (1 - target)
    alpha_t = alpha * target + (1 - alpha) * (1 - target)
    return (alpha_t * (1 - p_t) ** gamma * ce).mean()


def mode_classification(logits: torch.Tensor, positive: torch.Tensor, cfg) -> torch.Tensor:
    """BCE (or focal BCE) of the confidence logits [N, K] against the one-hot positive anchor, averaged over frames
    and, with ``cls_reduction: mean`` (the released code), over the K anchors too; ``sum_anchors`` sums over the
    anchors as the paper's L_plan writes it (K times larger)."""
    target = F.one_hot(positive, logits.shape[-1]).to(logits.dtype)
    if cfg.focal:
        loss = focal_bce(logits, target, float(cfg.focal_gamma), float(cfg.focal_alpha))
    else:
        loss = F.binary_cross_entropy_with_logits(logits, target)
    reduction = cfg.get("cls_reduction", "mean")
    if reduction not in ("mean", "sum_anchors"):
        raise ValueError(f"model.loss.cls_reduction must be 'mean' or 'sum_anchors', got {reduction!r}")
    return loss * logits.shape[-1] if reduction == "sum_anchors" else loss


def planning_loss(layer_outputs, positive: torch.Tensor, gt: torch.Tensor, waypoint_mask: torch.Tensor,
                  cfg) -> dict[str, torch.Tensor]:
    """L_plan = Σ_layers λ_wp·L1(positive mode, GT) + λ_cls·BCE(confidences), returned as weighted terms."""
    rows = torch.arange(gt.shape[0], device=gt.device)
    if rows.numel() == 0:  # no frame with a valid waypoint in this batch: zero terms, still in the graph
        zero = sum(points.sum() + logits.sum() for points, logits in layer_outputs) * 0
        return {"loss_wp": zero, "loss_cls": zero}
    wp = cls = gt.new_zeros(())
    for points, logits in layer_outputs:
        wp = wp + masked_l1(points[rows, positive], gt, waypoint_mask)
        cls = cls + mode_classification(logits, positive, cfg)
    return {"loss_wp": float(cfg.lambda_wp) * wp, "loss_cls": float(cfg.lambda_cls) * cls}


def action_cross_entropy(logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """CE over frames with a known label (−1 ignored); 0 (with a graph) when none is known."""
    known = labels >= 0
    if not known.any():
        return logits.sum() * 0
    return F.cross_entropy(logits[known].float(), labels[known])
