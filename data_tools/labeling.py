"""Meta-action labels from the expert trajectory (not from the route planner's ``gt_command``).

Lateral (per frame t, along the driven path; distances are arc lengths of the path):

1. Turn window end e = first frame whose travelled distance from t reaches ``turn_horizon_m`` (capped at
   ``max_horizon_frames`` and at the route end). Less than ``min_distance_m`` travelled -> -1 (standing; the
   future says nothing about the intended manoeuvre).
2. TURN: heading change over the turn window |Δψ| >= ``turn_heading_deg`` *and* the window touches a junction
   (``is_junction``) -> LEFT (Δψ > 0) / RIGHT. Heading changes without a junction are road curvature -> LANEFOLLOW.
3. LANE CHANGE, over the window from a (``lane_change_behind_m`` back) to b (``lane_change_ahead_m`` ahead):
   * the headings at a and b agree within ``lane_change_max_heading_deg`` (a lane change ends parallel to where
     it started; a turn does not), and each end is settled: its heading differs by at most
     ``lane_change_settle_deg`` from the heading ``lane_change_settle_m`` further out (an end inside another
     lane change is tilted; between two changes to the same side the tilted ends are parallel too);
   * b is displaced sideways from a by D >= the lane-change offset (``lane_change_offset_fraction`` x
     ``lane_width_m``, or ``lane_change_offset_m`` when set) across the mean heading of a and b, to the same
     side seen along the heading at a and along the heading at b (a curve entry or exit, which also ends with
     a small net heading change, gives opposite signs);
   * the *remaining* displacement R from t to b, on that side, is still >= ``lane_change_remaining_fraction``
     x ``lane_width_m`` (the manoeuvre is not over yet);
   -> CHANGELANELEFT (left +) / CHANGELANERIGHT. Looking back lets a frame late in a change see the whole
   change although only a little of it lies ahead; looking ahead labels the frames just before it (CARLA's
   route planner switches its current node to the lane-change node ~7.5 m early; the embedded world marks the
   change itself). With ``lane_change_outside_junctions`` a window touching a junction is never a lane change
   (planners do not change lanes inside one; roundabout curves can end parallel to where they started). A slow
   S-curve moves the path by much less than half a lane within the window, so it stays LANEFOLLOW.
4. STRAIGHT when the turn window touches a junction, else LANEFOLLOW.

Longitudinal (ablation head), from the speed ``longitudinal_horizon_frames`` ahead (v_h) vs now (v_0):
STOP if v_h < ``stop_speed_mps``; ACCELERATE if v_h - v_0 >= ``accelerate_delta_mps``; DECELERATE if
v_0 - v_h >= ``decelerate_delta_mps``; else KEEP; -1 when the horizon runs past the route end.
All thresholds live in ``conf/labeling/default.yaml``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from lad_drive.config import dataclass_from_mapping
from lad_drive.constants import LATERAL_ACTION_INDEX, LATERAL_ACTIONS, road_option_to_lateral_action
from lad_drive.data.frames import gps_to_ego, relative_yaw

LEFT, RIGHT, STRAIGHT, LANEFOLLOW, CHANGELANELEFT, CHANGELANERIGHT = (LATERAL_ACTION_INDEX[a] for a in LATERAL_ACTIONS)
ACCELERATE, DECELERATE, KEEP, STOP = range(4)
UNKNOWN = -1


@dataclass(frozen=True)
class LabelingConfig:
    turn_horizon_m: float = 20.0
    max_horizon_frames: int = 100
    min_distance_m: float = 2.0
    turn_heading_deg: float = 30.0
    lane_width_m: float = 3.5
    lane_change_ahead_m: float = 25.0
    lane_change_behind_m: float = 25.0
    lane_change_offset_fraction: float = 0.5
    lane_change_offset_m: float | None = None
    lane_change_remaining_fraction: float = 0.03
    lane_change_max_heading_deg: float = 8.0
    lane_change_settle_m: float = 5.0
    lane_change_settle_deg: float = 3.0
    lane_change_outside_junctions: bool = True
    longitudinal_horizon_frames: int = 25
    stop_speed_mps: float = 0.5
    accelerate_delta_mps: float = 1.0
    decelerate_delta_mps: float = 1.0

    @classmethod
    def from_config(cls, cfg: Mapping | None) -> LabelingConfig:
        return dataclass_from_mapping(cls, cfg, "labeling")

    @property
    def lane_change_threshold_m(self) -> float:
        """Sideways displacement (m) that makes a lane change: the explicit metres, else a share of a lane."""
        if self.lane_change_offset_m is not None:
            return float(self.lane_change_offset_m)
        return self.lane_change_offset_fraction * self.lane_width_m


def _window_end(s: np.ndarray, t: int, horizon_m: float, max_frames: int) -> int:
    last = min(len(s) - 1, t + max_frames)
    reached = np.searchsorted(s[t : last + 1], s[t] + horizon_m, side="left")
    return int(min(t + reached, last))


def _window_start(s: np.ndarray, t: int, horizon_m: float, max_frames: int, first_allowed: int) -> int:
    """Latest frame at least ``horizon_m`` behind t (not before ``first_allowed`` nor ``max_frames`` back)."""
    first = max(first_allowed, t - max_frames)
    reached = np.searchsorted(s[first : t + 1], s[t] - horizon_m, side="right")
    return int(max(first + reached - 1, first))


def _lane_change(gps: np.ndarray, theta: np.ndarray, ends: tuple[int, int, int, int], t: int,
                 cfg: LabelingConfig) -> int | None:
    """CHANGELANELEFT / CHANGELANERIGHT when the path a -> b is a lane change still under way at t, else None.

    ``ends`` = (a_out, a, b, b_out): the window's ends and the frames ``lane_change_settle_m`` beyond them.
    """
    a_out, a, b, b_out = ends
    net_heading = float(relative_yaw(theta[b], theta[a]))
    if abs(net_heading) > math.radians(cfg.lane_change_max_heading_deg):
        return None
    settle = math.radians(cfg.lane_change_settle_deg)
    if abs(relative_yaw(theta[a], theta[a_out])) > settle or abs(relative_yaw(theta[b_out], theta[b])) > settle:
        return None
    lanes_theta = float(theta[a]) - 0.5 * net_heading  # compass of the mean heading (relative_yaw flips the sign)
    across = float(gps_to_ego(gps[b], gps[a], lanes_theta)[1])
    side_at_a = float(gps_to_ego(gps[b], gps[a], theta[a])[1])
    side_at_b = float(gps_to_ego(gps[b], gps[a], theta[b])[1])
    remaining = float(gps_to_ego(gps[b], gps[t], lanes_theta)[1])
    if min(across * side_at_a, across * side_at_b, across * remaining) <= 0.0:
        return None
    if abs(across) < cfg.lane_change_threshold_m:
        return None
    if abs(remaining) < cfg.lane_change_remaining_fraction * cfg.lane_width_m:
        return None
    return CHANGELANELEFT if across > 0 else CHANGELANERIGHT


def lateral_labels(gps: np.ndarray, theta: np.ndarray, is_junction: np.ndarray, cfg: LabelingConfig) -> np.ndarray:
    """Lateral meta-action per frame (int64, -1 unknown); frames whose look-ahead contains NaN poses are -1.

    A NaN pose behind t only shortens the lane-change look-back (it starts after the broken frame).
    """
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
    # first_valid[t]: the earliest frame of the run of valid frames that ends at t.
    first_valid = np.maximum.accumulate(np.where(valid, 0, np.arange(n) + 1))
    junction_prefix = np.concatenate([[0], np.cumsum(junction)])
    turn_thr = math.radians(cfg.turn_heading_deg)
    for t in range(n):
        e_turn = _window_end(s, t, cfg.turn_horizon_m, cfg.max_horizon_frames)
        e_lc = _window_end(s, t, cfg.lane_change_ahead_m, cfg.max_horizon_frames)
        if bad_prefix[max(e_turn, e_lc) + 1] - bad_prefix[t] > 0:
            continue
        if s[e_turn] - s[t] < cfg.min_distance_m:
            continue
        touches_junction = junction_prefix[e_turn + 1] - junction_prefix[t] > 0
        d_turn = float(relative_yaw(theta[e_turn], theta[t]))
        if abs(d_turn) >= turn_thr and touches_junction:
            labels[t] = LEFT if d_turn > 0 else RIGHT
            continue
        a = _window_start(s, t, cfg.lane_change_behind_m, cfg.max_horizon_frames, int(first_valid[t]))
        in_junction = cfg.lane_change_outside_junctions and junction_prefix[e_lc + 1] - junction_prefix[a] > 0
        change = None
        if not in_junction:
            a_out = _window_start(s, a, cfg.lane_change_settle_m, cfg.max_horizon_frames, int(first_valid[a]))
            b_out = _window_end(s, e_lc, cfg.lane_change_settle_m, cfg.max_horizon_frames)
            if bad_prefix[b_out + 1] - bad_prefix[e_lc] > 0:
                b_out = e_lc
            change = _lane_change(gps, theta, (a_out, a, e_lc, b_out), t, cfg)
        if change is not None:
            labels[t] = change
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
