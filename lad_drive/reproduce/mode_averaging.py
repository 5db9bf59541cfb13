"""Mode-averaging failure rate: how often a predicted trajectory lies *between* the valid modes of a scene.

Definition (used in docs/results.md). A scene at one instant admits a set of valid modes ``M = {m_1 … m_J}``
(expert futures [5, 2] of the same scene under different instructions, e.g. turn left / go straight / turn
right at the same crossroads). For a prediction ``p`` made under the instruction of mode ``m_i`` let ``q`` be its
endpoint (waypoint at 2.5 s) and ``e_j`` the endpoints of the modes. With thresholds ``far_m`` and
``hull_tolerance_m``, the prediction is

* ``instructed`` — ``‖q − e_i‖ ≤ far_m`` (it follows the instructed mode);
* ``other_mode`` — not instructed, but ``‖q − e_j‖ ≤ far_m`` for another ``j`` (a committed wrong choice);
* ``averaged``   — farther than ``far_m`` from every endpoint, yet within ``hull_tolerance_m`` of their convex
  hull (it sits *between* the modes: the regression failure the diffusion decoder is meant to avoid);
* ``off_mode``   — farther than ``far_m`` from every endpoint and outside the (tolerance-dilated) hull.

The mode-averaging failure rate is the share of ``averaged`` among all scored predictions. Endpoints carry the
decision (a left and a right future share their first metres), which is why only ``q`` is compared. Where the
mean of the modes falls on a valid mode (straight between left and right) averaging cannot be told from choosing
that mode, so the rate is a lower bound; ``other_mode`` then absorbs it.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from itertools import combinations

import numpy as np

MODE_OUTCOMES: tuple[str, ...] = ("instructed", "other_mode", "averaged", "off_mode")


def _point_segment_distance(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    denom = float(ab @ ab)
    t = 0.0 if denom == 0.0 else float(np.clip((q - a) @ ab / denom, 0.0, 1.0))
    return float(np.linalg.norm(q - (a + t * ab)))


def _inside_triangle(q: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> bool:
    def cross(o, u, v):
        return (u[0] - o[0]) * (v[1] - o[1]) - (u[1] - o[1]) * (v[0] - o[0])

    d1, d2, d3 = cross(a, b, q), cross(b, c, q), cross(c, a, q)
    if cross(a, b, c) == 0.0:  # degenerate (collinear) triangle: covered by its edges
        return False
    has_neg = d1 < 0 or d2 < 0 or d3 < 0
    has_pos = d1 > 0 or d2 > 0 or d3 > 0
    return not (has_neg and has_pos)


def distance_to_convex_hull(point: Sequence[float], vertices: Sequence[Sequence[float]]) -> float:
    """Euclidean distance from a 2-D point to the convex hull of ``vertices`` (0 inside).

    In 2-D the hull is the union of the triangles on its vertices (Carathéodory), so for the handful of modes
    of a scene it is exact to take the minimum over every vertex pair (segment) and triple (triangle).
    """
    q = np.asarray(point, dtype=np.float64).reshape(2)
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 2)
    if len(v) == 0:
        raise ValueError("distance_to_convex_hull needs at least one vertex")
    if len(v) == 1:
        return float(np.linalg.norm(q - v[0]))
    for a, b, c in combinations(v, 3):
        if _inside_triangle(q, a, b, c):
            return 0.0
    return min(_point_segment_distance(q, a, b) for a, b in combinations(v, 2))


def classify_prediction(prediction: np.ndarray, modes: np.ndarray, instructed: int, far_m: float,
                        hull_tolerance_m: float) -> str:
    """One of :data:`MODE_OUTCOMES` for ``prediction`` [5, 2] against ``modes`` [J, 5, 2] (see module docstring)."""
    q = np.asarray(prediction, dtype=np.float64)[-1]
    ends = np.asarray(modes, dtype=np.float64)[:, -1]
    if not 0 <= instructed < len(ends):
        raise ValueError(f"instructed mode {instructed} out of range for {len(ends)} modes")
    dist = np.linalg.norm(ends - q, axis=-1)
    if dist[instructed] <= far_m:
        return "instructed"
    if (dist <= far_m).any():
        return "other_mode"
    if distance_to_convex_hull(q, ends) <= hull_tolerance_m:
        return "averaged"
    return "off_mode"


def mode_averaging_rates(cases: Iterable[tuple[np.ndarray, np.ndarray, int]], far_m: float,
                         hull_tolerance_m: float) -> dict:
    """Share of each outcome over ``(prediction [5,2], modes [J,5,2], instructed index)`` cases.

    Returns ``{"count": N, "counts": {outcome: n}, "rates": {outcome: n / N}, "mode_averaging_rate": …}``;
    rates are NaN when there is nothing to score.
    """
    counts = dict.fromkeys(MODE_OUTCOMES, 0)
    for prediction, modes, instructed in cases:
        counts[classify_prediction(prediction, modes, instructed, far_m, hull_tolerance_m)] += 1
    total = sum(counts.values())
    rates = {k: (n / total if total else float("nan")) for k, n in counts.items()}
    return {"count": total, "counts": counts, "rates": rates, "mode_averaging_rate": rates["averaged"]}
