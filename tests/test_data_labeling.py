"""Meta-action labels from the expert trajectory on clear manoeuvres with known geometry."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from data_tools.labeling import (
    ACCELERATE,
    DECELERATE,
    KEEP,
    STOP,
    LabelingConfig,
    confusion_matrix,
    gt_command_labels,
    lateral_labels,
    longitudinal_labels,
    plot_confusion,
)
from data_tools.testgen import route_kinematics
from lad_drive.constants import LATERAL_ACTION_INDEX as A


def _labels(maneuver: str, seed: int = 0):
    kin = route_kinematics(maneuver, np.random.default_rng(seed))
    return kin, lateral_labels(kin["gps"], kin["theta"], kin["is_junction"], LabelingConfig())


@pytest.mark.parametrize(
    ("maneuver", "action"),
    [("turn_left", "LEFT"), ("turn_right", "RIGHT"), ("straight_junction", "STRAIGHT")],
)
def test_junction_manoeuvres(maneuver, action):
    kin, labels = _labels(maneuver)
    start = kin["maneuver_start_frame"]
    # Entering the junction core, the expert's future is the manoeuvre itself.
    assert (labels[start - 5 : start + 5] == A[action]).all()
    assert (labels[:10] == A["LANEFOLLOW"]).all()  # 35 m of straight road before it


@pytest.mark.parametrize(("maneuver", "action"), [("lane_change_left", "CHANGELANELEFT"),
                                                  ("lane_change_right", "CHANGELANERIGHT")])
def test_lane_changes(maneuver, action):
    kin, labels = _labels(maneuver, seed=1)
    start, end = kin["maneuver_start_frame"], kin["maneuver_end_frame"]
    # gt_command marks the change itself (30 m here): its frames are the lane change, start to finish ...
    assert (labels[start + 10 : end - 10] == A[action]).all()
    # ... while the straight road well before and well after it is lane following.
    assert (labels[: start - 20] == A["LANEFOLLOW"]).all()
    assert (labels[end + 20 : len(labels) - 10] == A["LANEFOLLOW"]).all()
    other = A["CHANGELANERIGHT"] if action == "CHANGELANELEFT" else A["CHANGELANELEFT"]
    assert not (labels == other).any()
    assert not (labels == A["LEFT"]).any() and not (labels == A["RIGHT"]).any()


def _drive(x: np.ndarray, y: np.ndarray, heading: float = 0.7, step_m: float = 0.6):
    """GNSS positions and compass of a car driving the local path (x, y) (x along the road, y left, metres) at
    ``step_m`` per 10 Hz frame, the road pointing ``heading`` rad CCW from GNSS +x. Compass is clockwise and
    GNSS y points the other way round, as in LMDrive (``lad_drive.data.frames.gps_to_ego``)."""
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    q = np.arange(0.0, s[-1], step_m)
    px, py = np.interp(q, s, x), np.interp(q, s, y)
    yaw = np.unwrap(np.arctan2(np.gradient(py), np.gradient(px))) + heading
    c, sn = np.cos(heading), np.sin(heading)
    east, north = c * px - sn * py, sn * px + c * py
    return np.stack([east, -north], axis=1), -yaw


def _lane_change_road(length_m: float = 24.0, offset_m: float = 3.5, lead_m: float = 60.0, tail_m: float = 60.0):
    """Straight road with one cosine lane change like the embedded world's (24 m long, one 3.5 m lane)."""
    x = np.arange(0.0, lead_m + length_m + tail_m, 0.05)
    u = np.clip((x - lead_m) / length_m, 0.0, 1.0)
    return x, offset_m * (0.5 - 0.5 * np.cos(np.pi * u))


def test_frames_late_in_a_lane_change_still_see_the_whole_change():
    x, y = _lane_change_road()
    gps, theta = _drive(x, y)
    junction = np.zeros(len(gps), dtype=bool)
    travelled = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(gps, axis=0), axis=1))])
    frame_at = {u: int(np.searchsorted(travelled, 60.0 + 24.0 * u)) for u in (0.1, 0.5, 0.7, 0.85, 1.0)}
    labels = lateral_labels(gps, theta, junction, LabelingConfig())
    # At 70 % of the change only 0.7 m of sideways travel is left ahead (less than half a lane), but the
    # look-back window still holds the whole change: the frame is part of the lane change.
    assert all(labels[frame_at[u]] == A["CHANGELANELEFT"] for u in (0.1, 0.5, 0.7, 0.85))
    # Once (almost) nothing is left ahead the change is over: the car follows its new lane.
    assert labels[frame_at[1.0]] == A["LANEFOLLOW"] and labels[frame_at[1.0] + 15] == A["LANEFOLLOW"]
    # Looking only ahead, the remaining displacement alone is too small late in the change.
    ahead_only = lateral_labels(gps, theta, junction, LabelingConfig(lane_change_behind_m=0.0))
    assert ahead_only[frame_at[0.7]] == A["LANEFOLLOW"]


def test_two_lane_changes_to_the_same_side_never_look_like_a_change_back():
    # Left, 20 m straight in the middle lane, left again (the embedded world chains straight pieces like this).
    x, first = _lane_change_road(lead_m=60.0, tail_m=104.0)
    _, second = _lane_change_road(lead_m=104.0, tail_m=60.0)
    gps, theta = _drive(x, first + second)
    junction = np.zeros(len(gps), dtype=bool)
    labels = lateral_labels(gps, theta, junction, LabelingConfig())
    # Around the middle lane, both window ends lie inside the two changes, tilted alike: read naively, the
    # straight piece between them is a change to the right. The settled-ends rule rejects that reading ...
    assert not (labels == A["CHANGELANERIGHT"]).any()
    unsettled = lateral_labels(gps, theta, junction, LabelingConfig(lane_change_settle_deg=180.0))
    assert (unsettled == A["CHANGELANERIGHT"]).any()
    # ... and both changes (24 m = 40 frames each) keep most of their frames.
    travelled = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(gps, axis=0), axis=1))])
    for start_m in (60.0, 104.0):
        change = slice(*np.searchsorted(travelled, [start_m, start_m + 24.0]))
        assert (labels[change] == A["CHANGELANELEFT"]).mean() > 0.5


def test_a_slow_s_curve_is_lane_follow_not_a_lane_change():
    # 12 deg left then 12 deg right on 500 m radii: the road ends parallel to where it started and 22 m to the
    # left of it, but within a 50 m window the path moves sideways by far less than half a lane.
    radius, sweep = 500.0, np.radians(12.0)
    ds = 0.05
    arc = np.arange(0.0, radius * sweep, ds)
    curvature = np.concatenate([np.zeros(int(50 / ds)), np.full(len(arc), 1 / radius),
                                np.full(len(arc), -1 / radius), np.zeros(int(50 / ds))])
    yaw = np.concatenate([[0.0], np.cumsum(curvature * ds)])
    x = np.concatenate([[0.0], np.cumsum(np.cos(yaw[:-1]) * ds)])
    y = np.concatenate([[0.0], np.cumsum(np.sin(yaw[:-1]) * ds)])
    assert y[-1] > 6 * 3.5
    gps, theta = _drive(x, y)
    labels = lateral_labels(gps, theta, np.zeros(len(gps), dtype=bool), LabelingConfig())
    known = labels[labels >= 0]
    assert len(known) > 300 and (known == A["LANEFOLLOW"]).all()


def test_lane_change_thresholds_are_a_share_of_the_lane_width():
    x, y = _lane_change_road(offset_m=2.0)  # a 2 m swerve: more than half of a 3.5 m lane ...
    gps, theta = _drive(x, y)
    junction = np.zeros(len(gps), dtype=bool)
    assert (lateral_labels(gps, theta, junction, LabelingConfig()) == A["CHANGELANELEFT"]).any()
    # ... but not of a 5 m lane, nor above an explicit 2.5 m threshold (the CLI's --lane-change-offset-m).
    for cfg in (LabelingConfig(lane_width_m=5.0), LabelingConfig(lane_change_offset_m=2.5)):
        assert not (lateral_labels(gps, theta, junction, cfg) == A["CHANGELANELEFT"]).any()


def test_no_lane_change_inside_a_junction():
    x, y = _lane_change_road()
    gps, theta = _drive(x, y)
    junction = np.ones(len(gps), dtype=bool)  # e.g. a roundabout's curves that happen to end parallel
    labels = lateral_labels(gps, theta, junction, LabelingConfig())
    assert not (labels >= A["CHANGELANELEFT"]).any()
    allowed = lateral_labels(gps, theta, junction, LabelingConfig(lane_change_outside_junctions=False))
    assert (allowed == A["CHANGELANELEFT"]).any()


def test_a_curve_without_junction_is_lane_follow():
    _, labels = _labels("lane_follow", seed=2)
    known = labels[labels >= 0]
    assert (known == A["LANEFOLLOW"]).all()


def test_labels_do_not_depend_on_the_start_heading():
    _, a = _labels("turn_left", seed=0)
    _, b = _labels("turn_left", seed=9)
    np.testing.assert_array_equal(a, b)


def test_standing_still_and_nan_poses_are_unknown():
    kin = route_kinematics("turn_left", np.random.default_rng(0))
    gps = kin["gps"].copy()
    gps[:20] = gps[0]  # standing for 2 s at the start ...
    gps[100] = np.nan  # ... and one broken frame
    labels = lateral_labels(gps, kin["theta"], kin["is_junction"], LabelingConfig(max_horizon_frames=15))
    assert (labels[:5] == -1).all()
    assert labels[100] == -1 and labels[99] == -1


def test_longitudinal_labels_follow_the_documented_thresholds():
    cfg = LabelingConfig(longitudinal_horizon_frames=5)
    speed = np.array([5, 5, 5, 5, 5, 5, 7, 7, 7, 7, 7, 3, 3, 3, 3, 3, 0.2, 0.2, 0.2, 0.2, 0.2], float)
    labels = longitudinal_labels(speed, cfg)
    assert labels[0] == KEEP and labels[1] == ACCELERATE  # 5 -> 5 ; 5 -> 7
    assert labels[6] == DECELERATE and labels[11] == STOP  # 7 -> 3 ; 3 -> 0.2
    assert (labels[-5:] == -1).all()  # the horizon runs past the end


def test_gt_command_void_is_masked_and_confusion_counts(tmp_path):
    gt = np.array([1, 2, 4, 4, -1, 5])
    np.testing.assert_array_equal(gt_command_labels(gt), [0, 1, 3, 3, -1, 4])
    labels = np.array([0, 2, 3, -1, 3, 3])
    m = confusion_matrix(gt, labels)
    assert m.shape == (6, 7) and m.sum() == 5  # VOID rows are not counted
    assert m[0, 0] == 1 and m[1, 2] == 1 and m[3, 3] == 1 and m[3, 6] == 1 and m[4, 3] == 1
    plot_confusion(m, tmp_path / "c.png")
    assert (tmp_path / "c.png").stat().st_size > 1000


def test_labeling_config_rejects_unknown_keys_and_bad_values():
    with pytest.raises(ValueError, match="unknown key"):
        LabelingConfig.from_config({"turn_deg": 10})
    with pytest.raises(ValueError, match="true or false"):
        LabelingConfig.from_config({"lane_change_outside_junctions": "no"})
    with pytest.raises(ValueError, match="must be a float"):
        LabelingConfig.from_config({"lane_width_m": "wide"})
    assert LabelingConfig.from_config({"turn_heading_deg": 45}).turn_heading_deg == 45.0
    assert LabelingConfig.from_config({"lane_change_offset_m": None}).lane_change_threshold_m == 0.5 * 3.5
    assert LabelingConfig.from_config({"lane_change_offset_m": 2}).lane_change_threshold_m == 2.0


def test_the_shipped_yaml_holds_every_knob_with_the_documented_defaults():
    from omegaconf import OmegaConf

    from data_tools.cli_support import CONF_DIR

    yaml = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "labeling" / "default.yaml"))
    assert set(yaml) == {f.name for f in fields(LabelingConfig)}
    assert LabelingConfig.from_config(yaml) == LabelingConfig()


def test_stop_and_go_route_gives_decelerate_stop_accelerate_in_order():
    kin = route_kinematics("stop_and_go", np.random.default_rng(0))
    labels = longitudinal_labels(kin["speed"], LabelingConfig())
    first = {a: int(np.argmax(labels == a)) for a in (DECELERATE, STOP, ACCELERATE)}
    assert all((labels == a).any() for a in first)
    assert first[DECELERATE] < first[STOP] < first[ACCELERATE]
    assert labels[0] == KEEP
    # A standing car still has a lateral label: it moves again within the 10 s look-ahead.
    lateral = lateral_labels(kin["gps"], kin["theta"], kin["is_junction"], LabelingConfig())
    assert (lateral[: len(lateral) - 10] == 3).all()
