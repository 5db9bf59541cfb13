"""Open-loop metrics shared by validation and `lad-eval openloop`.

Everything is accumulated as sums over valid frames/waypoints (padded frames and masked waypoints count for
nothing), so per-rank sums can be added across DDP processes before the ratios are taken: a torchmetrics ``Metric``
whose states are those sums (``dist_reduce_fx="sum"``), so ``compute`` under DDP reduces them over the ranks.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
from torchmetrics import Metric

from lad_drive.constants import LATERAL_ACTIONS, NUM_LATERAL_ACTIONS, NUM_WAYPOINTS, WAYPOINT_DT_S

HORIZONS_S = tuple(round(WAYPOINT_DT_S * (i + 1), 2) for i in range(NUM_WAYPOINTS))  # 0.5 ... 2.5 s


class OpenLoopMetrics(Metric):
    """Running sums of trajectory, action and calibration statistics; :meth:`compute` turns them into metrics.

    Its states are not saved with a checkpoint (torchmetrics' default), so a system that holds it keeps its keys."""

    full_state_update = False
    SUMS = {"l2_sum": (NUM_WAYPOINTS,), "l2_count": (NUM_WAYPOINTS,),  # per horizon, best (highest-confidence) mode
            "ade_sum": (), "fde_sum": (), "traj_frames": (), "fde_frames": (), "min_ade_sum": (), "min_fde_sum": (),
            "diversity_sum": (), "diversity_frames": (),
            "confusion": (NUM_LATERAL_ACTIONS, NUM_LATERAL_ACTIONS)}  # rows = ground truth, cols = prediction

    def __init__(self, num_calibration_bins: int = 10):
        super().__init__()
        self.num_bins = int(num_calibration_bins)
        shapes = {**self.SUMS, "bin_count": (self.num_bins,), "bin_conf": (self.num_bins,),
                  "bin_correct": (self.num_bins,)}
        for name, shape in shapes.items():
            self.add_state(name, default=torch.zeros(shape, dtype=torch.float64), dist_reduce_fx="sum")

    @property
    def sums(self) -> dict[str, torch.Tensor]:
        return {name: getattr(self, name) for name in self._defaults}

    @torch.no_grad()
    def update(self, prediction: Mapping[str, torch.Tensor], targets: Mapping[str, torch.Tensor],
               frame_mask: torch.Tensor) -> None:
        """Add a batch: ``prediction`` from ``model.predict`` and the C2 targets (all [B,T,...])."""
        s = self.sums  # the state tensors themselves: updated in place
        gt = targets["waypoints"].float()
        wp_mask = targets["waypoint_mask"].bool() & frame_mask.bool()[..., None]
        err = (prediction["trajectory"].float() - gt).norm(dim=-1)  # [B,T,5]
        m = wp_mask.to(err.dtype)
        s["l2_sum"] += (err * m).sum(dim=(0, 1)).double()
        s["l2_count"] += m.sum(dim=(0, 1)).double()
        frame_has = wp_mask.any(-1)
        per_frame_ade = (err * m).sum(-1) / m.sum(-1).clamp(min=1)
        s["ade_sum"] += per_frame_ade[frame_has].sum().double()
        s["traj_frames"] += frame_has.sum().double()
        full = wp_mask.all(-1)  # FDE only where the final waypoint is supervised
        s["fde_sum"] += err[..., -1][full].sum().double()
        s["fde_frames"] += full.sum().double()
        modes = prediction.get("modes")
        if modes is None:
            modes = prediction["trajectory"][:, :, None]
        mode_err = (modes.float() - gt[:, :, None]).norm(dim=-1)  # [B,T,K,5]
        mode_ade = (mode_err * m[:, :, None]).sum(-1) / m[:, :, None].sum(-1).clamp(min=1)  # [B,T,K]
        s["min_ade_sum"] += mode_ade.min(-1).values[frame_has].sum().double()
        s["min_fde_sum"] += mode_err[..., -1].min(-1).values[full].sum().double()
        if modes.shape[2] > 1:
            finals = modes[..., -1, :].float()  # [B,T,K,2]
            pairwise = torch.cdist(finals, finals)  # [B,T,K,K]
            k = modes.shape[2]
            diversity = pairwise.sum((-1, -2)) / (k * (k - 1))
            valid = frame_mask.bool()
            s["diversity_sum"] += diversity[valid].sum().double()
            s["diversity_frames"] += valid.sum().double()
        probs = prediction.get("action_probs")
        labels = targets.get("lateral_action")
        if probs is not None and labels is not None:
            valid = frame_mask.bool() & (labels >= 0)
            p, y = probs[valid].float(), labels[valid].long()
            if p.numel():
                pred = p.argmax(-1)
                s["confusion"] += torch.bincount(
                    y * NUM_LATERAL_ACTIONS + pred, minlength=NUM_LATERAL_ACTIONS**2
                ).view(NUM_LATERAL_ACTIONS, NUM_LATERAL_ACTIONS).double()
                conf = p.max(-1).values
                bins = (conf * self.num_bins).long().clamp(max=self.num_bins - 1)
                s["bin_count"] += torch.bincount(bins, minlength=self.num_bins).double()
                s["bin_conf"] += torch.bincount(bins, weights=conf.double(), minlength=self.num_bins)
                s["bin_correct"] += torch.bincount(bins, weights=(pred == y).double(), minlength=self.num_bins)

    def compute(self) -> dict:
        """Metrics as plain Python numbers/lists (JSON-ready); NaN where nothing was counted."""
        s = {k: v.detach().cpu() for k, v in self.sums.items()}
        ratio = lambda a, b: float(a / b) if float(b) > 0 else float("nan")  # noqa: E731
        out: dict = {
            "l2": {f"{h:.1f}s": ratio(s["l2_sum"][i], s["l2_count"][i]) for i, h in enumerate(HORIZONS_S)},
            "ade": ratio(s["ade_sum"], s["traj_frames"]),
            "fde": ratio(s["fde_sum"], s["fde_frames"]),
            "min_ade": ratio(s["min_ade_sum"], s["traj_frames"]),
            "min_fde": ratio(s["min_fde_sum"], s["fde_frames"]),
            "mode_diversity": ratio(s["diversity_sum"], s["diversity_frames"]),
            "num_frames": int(s["traj_frames"]),
        }
        out["l2_avg"] = ratio(s["l2_sum"].sum(), s["l2_count"].sum())
        cm = s["confusion"]
        total = cm.sum()
        out["action_accuracy"] = ratio(cm.diag().sum(), total)
        out["action_recall"] = {name: ratio(cm[i, i], cm[i].sum()) for i, name in enumerate(LATERAL_ACTIONS)}
        present = [r for i, r in enumerate(out["action_recall"].values()) if float(cm[i].sum()) > 0]
        # Mean recall over the classes present in the ground truth: a head that always answers the majority
        # class scores 1 / (number of classes) here, whatever the class shares.
        out["action_macro_recall"] = sum(present) / len(present) if present else float("nan")
        out["confusion"] = cm.long().tolist()
        counts = s["bin_count"]
        out["ece"] = float((counts * (s["bin_conf"] - s["bin_correct"]).abs() / counts.clamp(min=1)).sum() / total) \
            if float(total) > 0 else float("nan")
        out["reliability"] = {
            "bin_edges": torch.linspace(0, 1, self.num_bins + 1).tolist(),
            "count": counts.long().tolist(),
            "confidence": [ratio(c, n) for c, n in zip(s["bin_conf"], counts)],
            "accuracy": [ratio(c, n) for c, n in zip(s["bin_correct"], counts)],
        }
        return out


def flat_scalars(metrics: Mapping, prefix: str) -> dict[str, float]:
    """The scalar entries of :meth:`OpenLoopMetrics.compute` as ``{prefix/name: value}`` for loggers."""
    flat: dict[str, float] = {}
    for key in ("ade", "fde", "min_ade", "min_fde", "mode_diversity", "l2_avg", "action_accuracy",
                "action_macro_recall", "ece"):
        value = metrics.get(key)
        if value is not None and value == value:  # skip NaN
            flat[f"{prefix}/{key}"] = float(value)
    for horizon, value in metrics.get("l2", {}).items():
        if value == value:
            flat[f"{prefix}/l2_{horizon}"] = float(value)
    for name, value in metrics.get("action_recall", {}).items():
        if value == value:
            flat[f"{prefix}/recall_{name}"] = float(value)
    return flat
