"""Meta-action labels from the expert trajectory (not from the route planner's ``gt_command``).

Lateral (per frame t, looking ahead along the driven path):

1. Window end e = first frame whose travelled distance from t reaches the horizon (capped at
   ``max_horizon_frames`` and at the route end). Less than ``min_distance_m`` travelled -> -1 (standing; the
   future says nothing about the intended manoeuvre).
2. TURN: heading change over the ``turn_horizon_m`` window |Δψ| >= ``turn_heading_deg`` *and* the window
   touches a junction (``is_junction``) -> LEFT (Δψ > 0) / RIGHT. Heading changes without a junction are road
   curvature -> LANEFOLLOW.
3. LANE CHANGE: over the ``lane_change_horizon_m`` window the heading returns (|Δψ| <= ``lane_change_max_heading_deg``)
   while the end point is displaced sideways by at least ``lane_change_offset_m``, to the same side both
   relative to the direction of travel at t and at e -> CHANGELANELEFT (left +) / CHANGELANERIGHT. (A curve
   entry or exit also ends with a small Δψ, but its two offsets have opposite signs.)
4. STRAIGHT when the turn window touches a junction, else LANEFOLLOW.

Longitudinal (ablation head), from the speed ``longitudinal_horizon_frames`` ahead (v_h) vs now (v_0):
STOP if v_h < ``stop_speed_mps``; ACCELERATE if v_h - v_0 >= ``accelerate_delta_mps``; DECELERATE if
v_0 - v_h >= ``decelerate_delta_mps``; else KEEP; -1 when the horizon runs past the route end.
All thresholds live in ``conf/labeling/default.yaml``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields

import numpy as np

from lad_drive.constants import LATERAL_ACTION_INDEX, LATERAL_ACTIONS, road_option_to_lateral_action
from lad_drive.data.frames import gps_to_ego, relative_yaw

LEFT, RIGHT, STRAIGHT, LANEFOLLOW, CHANGELANELEFT, CHANGELANERIGHT = (LATERAL_ACTION_INDEX[a] for a in LATERAL_ACTIONS)
ACCELERATE, DECELERATE, KEEP, STOP = range(4)
UNKNOWN = -1


@dataclass(frozen=True)
class LabelingConfig:
    turn_horizon_m: float = 20.0
    lane_change_horizon_m: float = 40.0
    max_horizon_frames: int = 100
    min_distance_m: float = 2.0
    turn_heading_deg: float = 30.0
    lane_change_offset_m: float = 1.5
    lane_change_max_heading_deg: float = 8.0
    longitudinal_horizon_frames: int = 25
    stop_speed_mps: float = 0.5
    accelerate_delta_mps: float = 1.0
    decelerate_delta_mps: float = 1.0

    @classmethod
    def from_config(cls, cfg: Mapping | None) -> LabelingConfig:
        if not cfg:
            return cls()
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(cfg) - known)
        if unknown:
            raise ValueError(f"labeling: unknown key(s) {unknown}; known: {sorted(known)}")
        return cls(**{k: type(getattr(cls(), k))(cfg[k]) for k in cfg})


def _window_end(s: np.ndarray, t: int, horizon_m: float, max_frames: int) -> int:
    last = min(len(s) - 1, t + max_frames)
    reached = np.searchsorted(s[t : last + 1], s[t] + horizon_m, side="left")
    return int(min(t + reached, last))


def lateral_labels(gps: np.ndarray, theta: np.ndarray, is_junction: np.ndarray, cfg: LabelingConfig) -> np.ndarray:
    """Lateral meta-action per frame (int64, -1 unknown); frames whose window contains NaN poses are -1."""
    gps = np.asarray(gps, dtype=np.float64).reshape(-1, 2)
    theta = np.asarray(theta, dtype=np.float64).reshape(-1)
    junction = np.asarray(is_junction, dtype=bool).reshape(-1)
    n = len(gps)
    labels = np.full(n, UNKNOWN, dtype=np.int64)
    if n == 0:
        return labels
    valid = np.isfinite(gps).all(axis=1) & np.isfinite(theta)
    step = np.linalg.norm(np.diff(gps, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(np.where(np.isfinite(step), step, 0.0))])
    bad_prefix = np.concatenate([[0], np.cumsum(~valid)])
    junction_prefix = np.concatenate([[0], np.cumsum(junction)])
    turn_thr = math.radians(cfg.turn_heading_deg)
    lc_thr = math.radians(cfg.lane_change_max_heading_deg)
    for t in range(n):
        e_turn = _window_end(s, t, cfg.turn_horizon_m, cfg.max_horizon_frames)
        e_lc = _window_end(s, t, cfg.lane_change_horizon_m, cfg.max_horizon_frames)
        if bad_prefix[max(e_turn, e_lc) + 1] - bad_prefix[t] > 0:
            continue
        if s[e_turn] - s[t] < cfg.min_distance_m:
            continue
        touches_junction = junction_prefix[e_turn + 1] - junction_prefix[t] > 0
        d_turn = float(relative_yaw(theta[e_turn], theta[t]))
        if abs(d_turn) >= turn_thr and touches_junction:
            labels[t] = LEFT if d_turn > 0 else RIGHT
            continue
        d_lc = float(relative_yaw(theta[e_lc], theta[t]))
        # Sideways displacement seen along the heading at t and along the heading at e: a lane change shows
        # the same offset in both (parallel start and end); curve entries/exits show opposite signs.
        lateral_start = float(gps_to_ego(gps[e_lc], gps[t], theta[t])[1])
        lateral_end = float(gps_to_ego(gps[e_lc], gps[t], theta[e_lc])[1])
        offset = min(abs(lateral_start), abs(lateral_end))
        same_side = lateral_start * lateral_end > 0
        if abs(d_lc) <= lc_thr and same_side and offset >= cfg.lane_change_offset_m:
            labels[t] = CHANGELANELEFT if lateral_start > 0 else CHANGELANERIGHT
            continue
        labels[t] = STRAIGHT if touches_junction else LANEFOLLOW
    return labels


def longitudinal_labels(speed: np.ndarray, cfg: LabelingConfig) -> np.ndarray:
    """Longitudinal meta-action per frame (0 ACCELERATE, 1 DECELERATE, 2 KEEP, 3 STOP; -1 unknown)."""
    speed = np.asarray(speed, dtype=np.float64).reshape(-1)
    n = len(speed)
    labels = np.full(n, UNKNOWN, dtype=np.int64)
    h = cfg.longitudinal_horizon_frames
    for t in range(max(0, n - h)):
        v0, vh = speed[t], speed[t + h]
        if not (np.isfinite(v0) and np.isfinite(vh)):
            continue
        if vh < cfg.stop_speed_mps:
            labels[t] = STOP
        elif vh - v0 >= cfg.accelerate_delta_mps:
            labels[t] = ACCELERATE
        elif v0 - vh >= cfg.decelerate_delta_mps:
            labels[t] = DECELERATE
        else:
            labels[t] = KEEP
    return labels


def gt_command_labels(gt_command: np.ndarray) -> np.ndarray:
    """The dataset's RoadOption (1..6) as lateral action (0..5); VOID/absent -> -1 (masked, never -2)."""
    return np.array([road_option_to_lateral_action(int(c)) for c in np.asarray(gt_command).reshape(-1)], np.int64)


def confusion_matrix(gt_command: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """6x7 counts: rows = gt_command class, columns = geometric label (last column = unknown, -1)."""
    gt = gt_command_labels(gt_command)
    labels = np.asarray(labels, dtype=np.int64).reshape(-1)
    matrix = np.zeros((len(LATERAL_ACTIONS), len(LATERAL_ACTIONS) + 1), dtype=np.int64)
    for g, p in zip(gt, labels):
        if g >= 0:
            matrix[g, p if p >= 0 else len(LATERAL_ACTIONS)] += 1
    return matrix


def plot_confusion(matrix: np.ndarray, path, title: str = "geometric label vs gt_command") -> None:
    """Row-normalised heat map with counts (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lad_drive.constants import LATERAL_ACTION_SHORT

    rows = matrix.sum(axis=1, keepdims=True)
    share = np.divide(matrix, np.maximum(rows, 1))
    fig, ax = plt.subplots(figsize=(7, 5.5))
    im = ax.imshow(share, cmap="Blues", vmin=0.0, vmax=1.0)
    for (i, j), count in np.ndenumerate(matrix):
        ax.text(j, i, str(count), ha="center", va="center", color="white" if share[i, j] > 0.5 else "black", fontsize=8)
    ax.set_xticks(range(matrix.shape[1]), [*LATERAL_ACTION_SHORT, "?"])
    ax.set_yticks(range(matrix.shape[0]), LATERAL_ACTION_SHORT)
    ax.set_xlabel("geometric label (expert trajectory)")
    ax.set_ylabel("gt_command (RoadOption - 1)")
    total = max(1, int(matrix[:, :-1].sum()))
    ax.set_title(f"{title}\nagreement {np.trace(matrix[:, :-1]) / total:.1%} of {total} labelled frames")
    fig.colorbar(im, ax=ax, label="share of row")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
