"""k-means trajectory anchors and the diffusion decoder's normalisation box (``lad-data anchors``).

Anchors are cluster centres of the expert 5-waypoint futures (ego frame, x forward, y left) of fully valid
frames. The normalisation box is derived from the data and *contains every anchor* plus the robust range of
the futures, widened by a margin: upstream's fixed box clipped 12 of its 20 anchors.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from lad_drive.constants import NUM_WAYPOINTS
from lad_drive.errors import CommandError
from lad_drive.models.anchors import ANCHORS_FILE, STATS_FILE

PLOT_FILE = "anchors.png"


def collect_futures(shard_urls, max_trajectories: int | None = None, seed: int = 0, progress: bool = False) -> np.ndarray:
    """All fully valid expert futures (N, 5, 2) of the shards, subsampled (seeded) above ``max_trajectories``."""
    from tqdm import tqdm

    from lad_drive.data.reader import read_clips

    chunks = []
    for clip in tqdm(read_clips(shard_urls, decode=False), desc="read futures", unit="clip", disable=not progress):
        valid = clip["waypoint_mask"].all(axis=1)
        chunks.append(clip["waypoints"][valid])
    futures = np.concatenate(chunks) if chunks else np.zeros((0, NUM_WAYPOINTS, 2), np.float32)
    if max_trajectories and len(futures) > max_trajectories:
        keep = np.random.default_rng(seed).choice(len(futures), size=max_trajectories, replace=False)
        futures = futures[np.sort(keep)]
    return futures.astype(np.float32)


def normalisation_box(anchors: np.ndarray, futures: np.ndarray, quantiles=(0.005, 0.995), margin: float = 1.0):
    """(low, high) per axis: union of the anchors' extent and the futures' robust range, plus ``margin``."""
    pts = futures.reshape(-1, 2)
    q_lo, q_hi = np.quantile(pts, quantiles[0], axis=0), np.quantile(pts, quantiles[1], axis=0)
    a = anchors.reshape(-1, 2)
    low = np.minimum(a.min(axis=0), q_lo) - margin
    high = np.maximum(a.max(axis=0), q_hi) + margin
    return low.astype(float), high.astype(float)


def fit_anchors_from_config(shard_urls, cfg, out_dir, progress: bool = True) -> dict:
    """:func:`fit_anchors` with a conf/anchors config (``data.anchors`` in the pipeline, the CLI's loaded file)."""
    return fit_anchors(shard_urls, k=int(cfg["k"]), seed=int(cfg["seed"]), out_dir=out_dir, n_init=int(cfg["n_init"]),
                       max_trajectories=cfg.get("max_trajectories"), quantiles=tuple(cfg["robust_quantiles"]),
                       margin=float(cfg["margin_m"]), plot_background=int(cfg["plot_background"]), progress=progress)


def fit_anchors(shard_urls, k: int = 20, seed: int = 0, out_dir=None, n_init: int = 10,
                max_trajectories: int | None = 200_000, quantiles=(0.005, 0.995), margin: float = 1.0,
                plot_background: int = 2000, progress: bool = False) -> dict:
    """Cluster the futures; write ``anchors.npy``, ``anchor_stats.json``, ``anchors.png`` to ``out_dir``.

    Returns the stats dict (also what ``anchor_stats.json`` holds) with the anchors under ``"anchors"``.
    """
    from sklearn.cluster import KMeans

    futures = collect_futures(shard_urls, max_trajectories, seed, progress)
    if len(futures) == 0:
        raise CommandError("no fully valid expert futures in the given shards (are the URLs right?)")
    if k < 1 or k > len(futures):
        raise CommandError(f"--k {k} needs at least {k} trajectories; the shards hold {len(futures)}")
    flat = futures.reshape(len(futures), -1).astype(np.float64)
    km = KMeans(n_clusters=k, random_state=seed, n_init=n_init).fit(flat)
    counts = np.bincount(km.labels_, minlength=k)
    order = np.lexsort((km.cluster_centers_[:, -1], km.cluster_centers_[:, -2]))  # by final x, then y: stable ids
    anchors = km.cluster_centers_[order].reshape(k, NUM_WAYPOINTS, 2).astype(np.float32)
    low, high = normalisation_box(anchors, futures, quantiles, margin)
    inside = bool(((anchors.reshape(-1, 2) >= low) & (anchors.reshape(-1, 2) <= high)).all())
    stats = {
        "normalisation": {"low": low.tolist(), "high": high.tolist()},
        "k": int(k),
        "seed": int(seed),
        "num_trajectories": int(len(futures)),
        "margin": float(margin),
        "robust_quantiles": [float(q) for q in quantiles],
        "cluster_sizes": counts[order].astype(int).tolist(),
        "inertia": float(km.inertia_),
        "frame": "ego: x forward, y left, metres; waypoints at 0.5 s",
        "all_anchors_inside": inside,
    }
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        np.save(out / ANCHORS_FILE, anchors, allow_pickle=False)
        (out / STATS_FILE).write_text(json.dumps(stats, indent=1))
        plot_anchors(anchors, futures, stats, out / PLOT_FILE, plot_background, seed)
    return {**stats, "anchors": anchors}


def plot_anchors(anchors: np.ndarray, futures: np.ndarray, stats: dict, path, background: int = 2000,
                 seed: int = 0) -> None:
    """Paper Fig. 3 style: anchors over a sample of GT futures, bird's-eye view (forward up, left to the left)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    fig, ax = plt.subplots(figsize=(5.5, 7))
    rng = np.random.default_rng(seed)
    sample = futures[rng.choice(len(futures), size=min(background, len(futures)), replace=False)]
    for f in sample:
        ax.plot(np.r_[0.0, -f[:, 1]], np.r_[0.0, f[:, 0]], color="0.8", lw=0.5, zorder=1)
    colours = plt.cm.turbo(np.linspace(0.05, 0.95, len(anchors)))
    for a, c in zip(anchors, colours):
        ax.plot(np.r_[0.0, -a[:, 1]], np.r_[0.0, a[:, 0]], "-o", color=c, ms=3, lw=1.6, zorder=3)
    low, high = stats["normalisation"]["low"], stats["normalisation"]["high"]
    ax.add_patch(Rectangle((-high[1], low[0]), high[1] - low[1], high[0] - low[0], fill=False, ls="--",
                           ec="k", lw=1, zorder=2, label="normalisation box"))
    ax.plot([0], [0], marker="^", color="k", ms=8, zorder=4)
    ax.set_xlabel("-y [m]   (left ←  → right)")
    ax.set_ylabel("x forward [m]")
    ax.set_aspect("equal")
    ax.set_title(f"{stats['k']} k-means anchors over {stats['num_trajectories']} expert futures")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
