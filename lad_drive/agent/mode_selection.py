"""Which of the decoder's modes the agent drives: the most confident one, or the most confident that heads where the
route goes.

Why (not in the paper; docs/closed_loop.md, "Toward the target point"; docs/results.md §35): the 20 modes usually
hold a plan that follows the route — driving the one nearest the route scores 70 DS where the most confident one
scores 39 — and the car has the route's target point as an input (LMDrive's RoutePlanner point, derived from the
route a leaderboard agent is handed; the shards' ``target_point``). A mode whose path passes far farther from that
point than another mode's is a different road or manoeuvre; among the modes that pass about as close as the
closest, the model's confidence still decides.
"""

from __future__ import annotations

import numpy as np

from lad_drive.agent.polyline import car_path, project


def path_distances(modes: np.ndarray, point: np.ndarray) -> np.ndarray:
    """[K]: the distance from ``point`` [2] to each mode's path — the polyline from the car (the ego-frame origin)
    through its waypoints [K, W, 2]."""
    point = np.asarray(point, dtype=np.float64).reshape(1, 2)
    return np.array([project(point, car_path(mode))[1][0] for mode in np.asarray(modes)])


def heading_for(modes: np.ndarray, point: np.ndarray, margin_m: float) -> np.ndarray:
    """[K] bool: the modes whose path passes within ``margin_m`` of the closest approach any mode makes to ``point``
    (the closest mode always qualifies)."""
    distance = path_distances(modes, point)
    return distance <= distance.min() + float(margin_m)


def most_confident(scores: np.ndarray, allowed: np.ndarray) -> int:
    """Index of the highest score among the ``allowed`` modes (at least one)."""
    return int(np.argmax(np.where(allowed, np.asarray(scores, dtype=np.float64), -np.inf)))


def toward_point(modes: np.ndarray, scores: np.ndarray, point: np.ndarray, margin_m: float) -> int:
    """Index of the highest-scoring mode among those whose path passes within ``margin_m`` of the closest approach
    any mode makes to ``point`` (the closest mode always qualifies, so there is always a choice)."""
    return most_confident(scores, heading_for(modes, point, margin_m))
