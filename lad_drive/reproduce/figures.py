"""Study figures: mode-averaging outcomes per row, calibration of p̂ per row, the counterfactual-intent panel.

Calibration reuses ``lad_drive.eval.plots.plot_reliability_diagram`` (the open-loop reliability bins); this
file only adds what is specific to the study. Bird's-eye convention as in the training plots: forward up, left
to the left (plot x = −y_left, plot y = x_forward).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from lad_drive.constants import LATERAL_ACTION_SHORT  # noqa: E402
from lad_drive.eval.plots import (  # noqa: E402
    action_probability_inset,
    plot_reliability_diagram,
    style_bev_axes,
)
from lad_drive.reproduce.mode_averaging import MODE_OUTCOMES  # noqa: E402

OUTCOME_COLOURS = {"instructed": "tab:green", "other_mode": "tab:orange", "averaged": "tab:red",
                   "off_mode": "tab:grey"}


def plot_mode_outcomes(rows: Mapping[str, Mapping[str, float]], title: str = "crossroads: where predictions land"
                       ) -> Figure:
    """Stacked horizontal bars of the outcome shares per row (``{row label: {outcome: rate}}``)."""
    labels = list(rows)
    fig, ax = plt.subplots(figsize=(7.5, 0.5 * len(labels) + 1.6))
    left = np.zeros(len(labels))
    for outcome in MODE_OUTCOMES:
        share = np.array([float(rows[r].get(outcome, 0.0) or 0.0) for r in labels])
        share = np.nan_to_num(share)
        ax.barh(labels, share, left=left, color=OUTCOME_COLOURS[outcome], label=outcome.replace("_", " "))
        left += share
    ax.set_xlim(0, 1)
    ax.set_xlabel("share of crossroads predictions")
    ax.invert_yaxis()
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=len(MODE_OUTCOMES), fontsize=7, frameon=False)
    ax.set_title(title, fontsize=9, pad=22)
    fig.tight_layout()
    return fig


def plot_calibration_grid(reliabilities: Mapping[str, tuple[Mapping, float]], columns: int = 3) -> Figure:
    """One reliability diagram per row (``{label: (reliability bins, ECE)}``), each drawn by the training plot."""
    labels = list(reliabilities)
    rows = max(1, int(np.ceil(len(labels) / columns)))
    fig, axes = plt.subplots(rows, columns, figsize=(3.3 * columns, 3.2 * rows), squeeze=False)
    for ax in axes.flat:
        ax.set_axis_off()
    for ax, label in zip(axes.flat, labels):
        reliability, ece = reliabilities[label]
        single = plot_reliability_diagram(reliability, ece)
        single.canvas.draw()
        ax.imshow(np.asarray(single.canvas.buffer_rgba()))
        ax.set_title(label, fontsize=7)
        plt.close(single)
    fig.tight_layout()
    return fig


def plot_counterfactual_panel(trajectories: Mapping[int, np.ndarray], predicted_probs: Sequence[float] | None = None,
                              ground_truth: np.ndarray | None = None, instruction: str = "", title: str = ""
                              ) -> Figure:
    """The same scene decoded with p̂ forced to each one-hot action (one colour per action), plus the model's own p̂.

    ``trajectories`` ``{action index: [5,2] ego-frame trajectory}``; ``predicted_probs`` [6] the unforced p̂.
    """
    fig, ax = plt.subplots(figsize=(5.2, 5.6))
    colours = plt.cm.tab10(np.arange(len(LATERAL_ACTION_SHORT)))
    for action, traj in trajectories.items():
        pts = np.concatenate([np.zeros((1, 2)), np.asarray(traj, dtype=np.float64).reshape(-1, 2)])
        ax.plot(-pts[:, 1], pts[:, 0], "-o", ms=3, lw=2, color=colours[int(action)],
                label=f"p̂ := one-hot {LATERAL_ACTION_SHORT[int(action)]}")
    if ground_truth is not None:
        gt = np.concatenate([np.zeros((1, 2)), np.asarray(ground_truth, dtype=np.float64).reshape(-1, 2)])
        ax.plot(-gt[:, 1], gt[:, 0], "--s", ms=3, lw=1.5, color="black", label="expert")
    style_bev_axes(ax)
    if predicted_probs is not None:
        probs = np.asarray(predicted_probs, dtype=np.float64).reshape(-1)
        action_probability_inset(ax, probs, colours[: len(probs)], [0.02, 0.64, 0.38, 0.32], "model's own p̂")
    heading = title or "counterfactual intent"
    fig.suptitle(f"{heading}\n{instruction}" if instruction else heading, fontsize=9)
    fig.tight_layout()
    return fig
