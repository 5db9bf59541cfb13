"""Trajectory anchors [K, 5, 2] (ego frame) and their normalisation box, as written by ``lad-data anchors``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from lad_drive.constants import NUM_WAYPOINTS, WAYPOINT_DT_S
from lad_drive.errors import ConfigError

ANCHORS_FILE = "anchors.npy"
STATS_FILE = "anchor_stats.json"


def load_anchors(directory: str | Path) -> tuple[np.ndarray, dict]:
    """``anchors.npy`` float32 [K, 5, 2] and ``anchor_stats.json`` (contract C3) of a ``lad-data anchors`` folder."""
    anchors_path, stats_path = Path(directory) / ANCHORS_FILE, Path(directory) / STATS_FILE
    for path in (anchors_path, stats_path):
        if not path.is_file():
            raise ConfigError(f"anchor file {str(path)!r} not found: run `lad-data anchors` or set data.anchors_dir")
    anchors = np.load(anchors_path, allow_pickle=False).astype(np.float32)
    stats = json.loads(stats_path.read_text(encoding="utf-8"))
    if anchors.ndim != 3 or anchors.shape[1:] != (NUM_WAYPOINTS, 2) or anchors.shape[0] != stats.get("k", len(anchors)):
        raise ConfigError(f"{anchors_path}: shape {anchors.shape} does not match k={stats.get('k')}: rerun `lad-data anchors`")
    return anchors, stats


def placeholder_anchors(num_modes: int, max_speed: float, max_curvature: float) -> torch.Tensor:
    """A deterministic fan of constant-speed, constant-curvature trajectories [K, 5, 2].

    Only for shape tests and parameter counts (``build_model`` without anchors); training always passes the
    k-means anchors of ``lad-data anchors``.
    """
    speeds = np.linspace(0.0, max_speed, num_modes)
    curvatures = np.linspace(-max_curvature, max_curvature, num_modes)[np.random.default_rng(0).permutation(num_modes)]
    times = WAYPOINT_DT_S * np.arange(1, NUM_WAYPOINTS + 1)
    arc = speeds[:, None] * times[None]
    heading = curvatures[:, None] * arc
    safe = np.where(np.abs(curvatures) > 1e-6, curvatures, 1.0)[:, None]
    x = np.where(np.abs(curvatures)[:, None] > 1e-6, np.sin(heading) / safe, arc)
    y = np.where(np.abs(curvatures)[:, None] > 1e-6, (1 - np.cos(heading)) / safe, 0.0)
    return torch.from_numpy(np.stack([x, y], axis=-1).astype(np.float32))


def box_from_stats(stats: dict | None, anchors: torch.Tensor, margin: float) -> tuple[list[float], list[float]]:
    """Normalisation box from ``anchor_stats["normalisation"]``; without stats, the anchors' extent ± margin."""
    if stats is None:
        low = (anchors.reshape(-1, 2).min(0).values - margin).tolist()
        high = (anchors.reshape(-1, 2).max(0).values + margin).tolist()
        return low, high
    try:
        norm = stats["normalisation"]
        return [float(v) for v in norm["low"]], [float(v) for v in norm["high"]]
    except (KeyError, TypeError) as exc:
        raise ConfigError("anchor_stats.json lacks normalisation.low/high: rerun `lad-data anchors`") from exc
