"""Figures people look at instead of reading numbers: anchors, a Fig.-4-style panel, confusion, reliability.

All functions return a matplotlib Figure (Agg backend, no display needed). Trajectories are drawn in a bird's-eye
view of the ego frame with forward pointing up and left pointing left (plot x = −y_left, plot y = x_forward).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from lad_drive.constants import IMAGENET_MEAN, IMAGENET_STD, LATERAL_ACTION_SHORT, LATERAL_ACTIONS  # noqa: E402


def _bev(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(points, dtype=np.float64)
    return -p[..., 1], p[..., 0]


def _with_origin(traj: np.ndarray) -> np.ndarray:
    return np.concatenate([np.zeros((1, 2)), np.asarray(traj, dtype=np.float64).reshape(-1, 2)], axis=0)


def style_bev_axes(ax) -> None:
    """Bird's-eye axes of the ego frame: the car at the origin (▲), left on the left, forward up, equal scale."""
    ax.plot([0], [0], marker="^", color="black", ms=9)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("← left   lateral (m)   right →")
    ax.set_ylabel("forward (m)")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=7)


def action_probability_inset(ax, probs: np.ndarray, colours: Sequence, rect: Sequence[float], title: str):
    """The p̂ bar inset of the paper's Fig. 4 (one bar per lateral action, in index order)."""
    inset = ax.inset_axes(list(rect))
    inset.bar(range(len(probs)), probs, color=list(colours))
    inset.set_xticks(range(len(probs)), LATERAL_ACTION_SHORT[: len(probs)], fontsize=6)
    inset.set_ylim(0, 1)
    inset.tick_params(axis="y", labelsize=6)
    inset.set_title(title, fontsize=7)
    return inset


def plot_anchors(anchors: np.ndarray, normalisation: Mapping | None = None, title: str = "trajectory anchors") -> Figure:
    """Every anchor as a polyline from the ego origin, plus the normalisation box the diffusion decoder uses."""
    anchors = np.asarray(anchors, dtype=np.float64)
    fig, ax = plt.subplots(figsize=(4.5, 5.5))
    colours = plt.cm.tab20(np.linspace(0, 1, max(1, len(anchors))))
    for i, anchor in enumerate(anchors):
        u, v = _bev(_with_origin(anchor))
        ax.plot(u, v, "-o", color=colours[i], ms=2.5, lw=1.2)
        ax.annotate(str(i), (u[-1], v[-1]), fontsize=6, color=colours[i])
    if normalisation:
        (x_lo, y_lo), (x_hi, y_hi) = normalisation["low"], normalisation["high"]
        ax.add_patch(plt.Rectangle((-y_hi, x_lo), y_hi - y_lo, x_hi - x_lo, fill=False, ls="--", color="grey",
                                   label="normalisation box"))
        ax.legend(loc="lower right", fontsize=7)
    ax.plot([0], [0], marker="^", color="black", ms=8)
    ax.set_xlabel("← left   lateral (m)   right →")
    ax.set_ylabel("forward (m)")
    ax.set_title(f"{title} (K = {len(anchors)})")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def plot_qualitative_panel(
    modes: np.ndarray,
    mode_scores: np.ndarray,
    ground_truth: np.ndarray | None,
    action_probs: np.ndarray | None,
    gt_action: int | None = None,
    instruction: str = "",
    image: np.ndarray | None = None,
    title: str = "",
) -> Figure:
    """Paper Fig. 4 style: modes as a heat map by confidence, the chosen mode bold, GT dashed, p̂ as a bar inset.

    ``modes`` [K,5,2] (ego frame), ``mode_scores`` [K] probabilities, ``action_probs`` [6]; ``image`` optional
    uint8 [H,W,3] front camera shown on the left.
    """
    modes = np.asarray(modes, dtype=np.float64).reshape(-1, *np.asarray(modes).shape[-2:])
    scores = np.asarray(mode_scores, dtype=np.float64).reshape(-1)
    ncols = 2 if image is not None else 1
    fig, axes = plt.subplots(1, ncols, figsize=(4.8 * ncols, 5.2), squeeze=False)
    if image is not None:
        axes[0, 0].imshow(np.asarray(image))
        axes[0, 0].set_axis_off()
        axes[0, 0].set_title("front camera", fontsize=9)
    ax = axes[0, -1]
    cmap = plt.cm.inferno_r
    norm = matplotlib.colors.Normalize(vmin=0.0, vmax=max(float(scores.max()), 1e-6))
    for k in np.argsort(scores):  # low confidence first, so confident modes sit on top
        u, v = _bev(_with_origin(modes[k]))
        ax.plot(u, v, "-", color=cmap(norm(scores[k])), lw=1.0 + 2.5 * norm(scores[k]), alpha=0.9)
    best = int(np.argmax(scores))
    u, v = _bev(_with_origin(modes[best]))
    ax.plot(u, v, "-o", color="tab:blue", lw=2.5, ms=3, label=f"chosen mode ({scores[best]:.2f})")
    if ground_truth is not None:
        u, v = _bev(_with_origin(ground_truth))
        ax.plot(u, v, "--s", color="tab:green", lw=1.8, ms=3, label="expert")
    sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(sm, ax=ax, fraction=0.04, pad=0.02, label="mode confidence")
    style_bev_axes(ax)
    if action_probs is not None:
        probs = np.asarray(action_probs, dtype=np.float64).reshape(-1)
        colours = ["tab:green" if i == gt_action else "tab:grey" for i in range(len(probs))]
        inset = action_probability_inset(ax, probs, colours, [0.02, 0.62, 0.42, 0.34], "p̂ (green = expert)")
        inset.yaxis.tick_right()
    heading = title or "qualitative result"
    fig.suptitle(f"{heading}\n{instruction}" if instruction else heading, fontsize=9)
    fig.tight_layout()
    return fig


def plot_confusion_matrix(confusion: Sequence[Sequence[float]], title: str = "lateral action confusion") -> Figure:
    """Row-normalised confusion (rows = expert action, columns = prediction) with raw counts in the cells."""
    cm = np.asarray(confusion, dtype=np.float64)
    rows = cm.sum(axis=1, keepdims=True)
    normed = np.divide(cm, rows, out=np.zeros_like(cm), where=rows > 0)
    fig, ax = plt.subplots(figsize=(5.2, 4.6))
    im = ax.imshow(normed, cmap="Blues", vmin=0, vmax=1)
    labels = LATERAL_ACTION_SHORT[: cm.shape[0]]
    ax.set_xticks(range(cm.shape[1]), labels)
    ax.set_yticks(range(cm.shape[0]), labels)
    for i in range(cm.shape[0]):
        for j in range(cm.shape[1]):
            ax.text(j, i, f"{int(cm[i, j])}", ha="center", va="center", fontsize=7,
                    color="white" if normed[i, j] > 0.5 else "black")
    ax.set_xlabel("predicted")
    ax.set_ylabel("expert")
    ax.set_title(title)
    fig.colorbar(im, ax=ax, fraction=0.046, label="recall share")
    fig.text(0.01, 0.01, " ".join(f"{s}={n}" for s, n in zip(LATERAL_ACTION_SHORT, LATERAL_ACTIONS)), fontsize=5)
    fig.tight_layout()
    return fig


def plot_reliability_diagram(reliability: Mapping, ece: float | None = None) -> Figure:
    """Accuracy vs confidence per bin (bars) against the diagonal; bar width shows the bin, counts annotated."""
    edges = np.asarray(reliability["bin_edges"], dtype=np.float64)
    acc = np.asarray(reliability["accuracy"], dtype=np.float64)
    conf = np.asarray(reliability["confidence"], dtype=np.float64)
    count = np.asarray(reliability["count"], dtype=np.int64)
    centres, width = (edges[:-1] + edges[1:]) / 2, np.diff(edges)
    fig, ax = plt.subplots(figsize=(4.6, 4.4))
    filled = count > 0
    ax.bar(centres[filled], acc[filled], width=width[filled] * 0.95, color="tab:blue", alpha=0.8, label="accuracy")
    ax.scatter(conf[filled], acc[filled], color="tab:orange", zorder=3, s=12, label="mean confidence")
    for c, a, n in zip(centres[filled], acc[filled], count[filled]):
        ax.text(c, min(a + 0.02, 0.97), str(n), ha="center", fontsize=6)
    ax.plot([0, 1], [0, 1], "--", color="grey", label="perfect calibration")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_xlabel("confidence max p̂")
    ax.set_ylabel("accuracy")
    ece_text = f" (ECE {ece:.3f})" if ece is not None and ece == ece else ""
    ax.set_title(f"reliability of p̂{ece_text}")
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    return fig


def save_figure(fig: Figure, path: str | Path, dpi: int = 110) -> Path:
    """Write a PNG (creating the folder) and close the figure."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def example_panels(example: Mapping[str, Any], num_panels: int, prefix: str) -> dict[str, Figure]:
    """One panel per clip (its last valid frame) from a stored batch of predictions."""

    pred, targets, mask = example["prediction"], example["targets"], example["frame_mask"]
    figures: dict[str, Figure] = {}
    for b in range(min(num_panels, mask.shape[0])):
        t = int(mask[b].nonzero().max()) if mask[b].any() else 0
        image = None
        rgb = example.get("rgb_front")
        if rgb is not None:
            img = rgb[b, t].float().permute(1, 2, 0).numpy() * np.array(IMAGENET_STD) + np.array(IMAGENET_MEAN)
            image = (np.clip(img, 0, 1) * 255).astype(np.uint8)
        label = int(targets["lateral_action"][b, t]) if "lateral_action" in targets else None
        keys = example.get("keys") or []
        figures[f"{prefix}_{b}"] = plot_qualitative_panel(
            pred["modes"][b, t].numpy(), pred["mode_scores"][b, t].numpy(), targets["waypoints"][b, t].numpy(),
            pred["action_probs"][b, t].numpy() if "action_probs" in pred else None,
            gt_action=label if label is not None and label >= 0 else None,
            instruction=str(example.get("instructions", [""] * (b + 1))[b]) if example.get("instructions") else "",
            image=image, title=f"{keys[b] if b < len(keys) else ''} frame {t}",
        )
    return figures
