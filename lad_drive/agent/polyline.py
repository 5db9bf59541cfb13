"""Points against the path a trajectory describes: the polyline from the car (the ego-frame origin) through its
waypoints. One projection for every rule that asks how far something is from where the car will drive (which mode
heads for the route's target point, what stands in the chosen mode's corridor)."""

from __future__ import annotations

import numpy as np


def car_path(waypoints: np.ndarray) -> np.ndarray:
    """[W + 1, 2]: the car (the origin), then the waypoints [W, 2] (ego frame), as float64."""
    waypoints = np.asarray(waypoints, dtype=np.float64).reshape(-1, 2)
    return np.vstack([np.zeros((1, 2)), waypoints])


def project(points: np.ndarray, path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For points [N, 2] and a polyline ``path`` [P, 2] (P >= 2): (the distance along the path to each point's
    nearest point on it, the distance across to it). A zero-length segment is harmless: its nearest point is its
    start, which its neighbours share."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    start, step = path[:-1], np.diff(path, axis=0)
    squared = (step * step).sum(-1)
    t = np.clip(((points[:, None] - start[None]) * step[None]).sum(-1) / np.maximum(squared, 1e-12)[None], 0.0, 1.0)
    across = np.linalg.norm(start[None] + t[..., None] * step[None] - points[:, None], axis=-1)  # [N, S]
    best = np.argmin(across, axis=1)
    rows = np.arange(len(points))
    lengths = np.sqrt(squared)
    offsets = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    return offsets[best] + t[rows, best] * lengths[best], across[rows, best]
