"""Meta-action labels from the expert trajectory (not from the route planner's ``gt_command``).

A label says what the expert's path does *within the planning horizon*, and it means the manoeuvre, not the
piece of it under the car: the approach to a left turn, the turn itself and the junction passage all read LEFT,
so one instruction ("turn left at the next intersection") maps to one label over its whole manoeuvre.

Lateral (per frame t, along the driven path; distances are arc lengths of the path):

1. The horizon is ``turn_horizon_m`` of the path ahead of t. A frame with no manoeuvre in it and less than
   ``min_distance_m`` travelled within ``max_horizon_frames`` -> -1 (standing; the future says nothing about the
   intended manoeuvre); a manoeuvre ahead labels a standing car too (waiting at a red light before its turn).
2. JUNCTION: the path's junction passages are the runs of ``is_junction`` frames (runs closer than
   ``junction_merge_gap_m`` are one passage: CARLA's flag flickers). Each passage has one manoeuvre, from the net
   heading change between the frame before it and the frame after it: LEFT (Δψ >= ``turn_heading_deg``),
   RIGHT (Δψ <= -``turn_heading_deg``), else STRAIGHT (through the junction; a roundabout's second exit).
   Frame t takes the manoeuvre of the first passage that it is inside, that starts within the horizon, or that
   it left less than ``junction_exit_m`` ago. Heading changes without a junction are road curvature.
3. LANE CHANGE: the path's lane changes are its *unsettled* stretches, where the heading turns by more than
   ``lane_change_settle_deg`` over ``lane_change_settle_m`` centred on the frame (unsettled runs closer than
   ``lane_change_merge_m`` are one stretch: the middle of a change runs straight, at an angle). A stretch is a
   lane change when it ends parallel to where it started (net heading within ``lane_change_max_heading_deg``;
   a turn or a curve does not) and displaced sideways by D >= the lane-change offset (``lane_change_offset_fraction``
   x ``lane_width_m``, or ``lane_change_offset_m`` when set) across the mean heading, to the same side seen
   along the heading at either end (a curve entry or exit gives opposite signs). With
   ``lane_change_outside_junctions`` a stretch touching a junction is never a lane change (planners do not change
   lanes inside one; roundabout curves can end parallel to where they started). Frame t is CHANGELANELEFT (left
   +) / CHANGELANERIGHT while the change starts within the horizon or is under way. A slow S-curve turns by less
   than the settle angle per window, so it stays LANEFOLLOW; a change inside a road curve reads LANEFOLLOW.
   When a lane change and a junction both lie within the horizon, the first one along the path wins.
4. Else LANEFOLLOW.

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

from lad_drive.config import typed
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
    junction_merge_gap_m: float = 3.0
    junction_exit_m: float = 0.0
    lane_width_m: float = 3.5
    lane_change_offset_fraction: float = 0.5
    lane_change_offset_m: float | None = None
    lane_change_max_heading_deg: float = 8.0
    lane_change_settle_m: float = 5.0
    lane_change_settle_deg: float = 3.0
    lane_change_merge_m: float = 13.0
    lane_change_outside_junctions: bool = True
    longitudinal_horizon_frames: int = 25
    stop_speed_mps: float = 0.5
    accelerate_delta_mps: float = 1.0
    decelerate_delta_mps: float = 1.0

    @classmethod
    def from_config(cls, cfg: Mapping | None) -> LabelingConfig:
        return typed(cls, cfg, "labeling")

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


def _arc_index(s: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Index of the frame at each travelled distance in ``targets`` (clipped to the path)."""
    return np.clip(np.searchsorted(s, targets, side="left"), 0, len(s) - 1)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive (first, last) frames of the runs of True in ``mask``."""
    frames = np.flatnonzero(mask)
    if len(frames) == 0:
        return []
    breaks = np.flatnonzero(np.diff(frames) > 1)
    return list(zip(np.concatenate([[frames[0]], frames[breaks + 1]]).tolist(),
                    np.concatenate([frames[breaks], [frames[-1]]]).tolist()))


def lane_change_segments(gps: np.ndarray, theta: np.ndarray, s: np.ndarray, valid: np.ndarray,
                         junction: np.ndarray, cfg: LabelingConfig) -> list[tuple[int, int, int]]:
    """``(first, last, CHANGELANELEFT | CHANGELANERIGHT)`` of every lane change of the path (rule 3)."""
    half = 0.5 * cfg.lane_change_settle_m
    ahead, behind = _arc_index(s, s + half), _arc_index(s, s - half)
    turning = np.abs(np.nan_to_num(relative_yaw(theta[ahead], theta[behind]), nan=0.0))
    unsettled = (turning > math.radians(cfg.lane_change_settle_deg)) & valid & valid[ahead] & valid[behind]
    out = []
    for first, last in merged_runs(unsettled, s, cfg.lane_change_merge_m):
        a, b = max(first - 1, 0), min(last + 1, len(s) - 1)
        if not (valid[a] and valid[b]):
            continue
        if cfg.lane_change_outside_junctions and junction[a : b + 1].any():
            continue
        net_heading = float(relative_yaw(theta[b], theta[a]))
        if abs(net_heading) > math.radians(cfg.lane_change_max_heading_deg):
            continue
        lanes_theta = float(theta[a]) - 0.5 * net_heading  # compass of the mean heading (relative_yaw flips the sign)
        across = float(gps_to_ego(gps[b], gps[a], lanes_theta)[1])
        side_at_a = float(gps_to_ego(gps[b], gps[a], theta[a])[1])
        side_at_b = float(gps_to_ego(gps[b], gps[a], theta[b])[1])
        if min(across * side_at_a, across * side_at_b) <= 0.0 or abs(across) < cfg.lane_change_threshold_m:
            continue
        out.append((first, last, CHANGELANELEFT if across > 0 else CHANGELANERIGHT))
    return out


def merged_runs(mask: np.ndarray, s: np.ndarray, merge_gap_m: float) -> list[tuple[int, int]]:
    """Inclusive (first, last) frames of the runs of True in ``mask``, runs less than ``merge_gap_m`` of travel
    apart merged into one (a flickering junction flag, the straight middle of a lane change)."""
    merged: list[list[int]] = []
    for first, last in _runs(mask):
        if merged and s[first] - s[merged[-1][1]] < merge_gap_m:
            merged[-1][1] = last
        else:
            merged.append([first, last])
    return [(a, b) for a, b in merged]


def passage_manoeuvre(theta: np.ndarray, passage: tuple[int, int], cfg: LabelingConfig) -> int:
    """LEFT / RIGHT / STRAIGHT from the net heading change across a junction passage (the frame before it to the
    frame after it); -1 when either heading is missing."""
    first, last = passage
    before, after = max(first - 1, 0), min(last + 1, len(theta) - 1)
    change = float(relative_yaw(theta[after], theta[before]))
    if not math.isfinite(change):
        return UNKNOWN
    if abs(change) < math.radians(cfg.turn_heading_deg):
        return STRAIGHT
    return LEFT if change > 0 else RIGHT


def lateral_labels(gps: np.ndarray, theta: np.ndarray, is_junction: np.ndarray, cfg: LabelingConfig) -> np.ndarray:
    """Lateral meta-action per frame (int64, -1 unknown); frames whose horizon contains NaN poses are -1."""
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
    passages = merged_runs(junction, s, cfg.junction_merge_gap_m)
    # Manoeuvres along the path as (first frame, last frame while it still counts, label), in path order.
    events = [(first, max(last, int(_arc_index(s, s[last] + cfg.junction_exit_m))),
               passage_manoeuvre(theta, (first, last), cfg)) for first, last in passages]
    events += lane_change_segments(gps, theta, s, valid, junction, cfg)
    events.sort()
    for t in range(n):
        e = _window_end(s, t, cfg.turn_horizon_m, cfg.max_horizon_frames)
        if bad_prefix[e + 1] - bad_prefix[t] > 0:
            continue
        # The horizon is a distance along the path: a car waiting at a red light 10 m before its turn is turning.
        ahead = next((label for first, last, label in events if last >= t and s[first] <= s[t] + cfg.turn_horizon_m),
                     None)
        if ahead is not None:
            labels[t] = ahead
        elif s[e] - s[t] >= cfg.min_distance_m:
            labels[t] = LANEFOLLOW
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
