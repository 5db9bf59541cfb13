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
    lane_change_segments,
    lateral_labels,
    longitudinal_labels,
    plot_confusion,
)
from data_tools.testgen import route_kinematics
from lad_drive.constants import LATERAL_ACTION_INDEX as A


def _labels(maneuver: str, seed: int = 0):
    kin = route_kinematics(maneuver, np.random.default_rng(seed))
    return kin, lateral_labels(kin["gps"], kin["theta"], kin["is_junction"], LabelingConfig())


def _travelled(gps: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(gps, axis=0), axis=1))])


@pytest.mark.parametrize(
    ("maneuver", "action"),
    [("turn_left", "LEFT"), ("turn_right", "RIGHT"), ("straight_junction", "STRAIGHT")],
)
def test_junction_manoeuvres_label_the_approach_the_junction_and_nothing_after(maneuver, action):
    kin, labels = _labels(maneuver)
    cfg = LabelingConfig()
    s = _travelled(kin["gps"])
    junction = np.flatnonzero(kin["is_junction"])
    first, last = junction[0], junction[-1]
    # One manoeuvre, one label: from the moment the junction is within the planning horizon, through the whole
    # passage (the frames at the junction entry used to read STRAIGHT before a turn's heading change showed) ...
    approach = (s >= s[first] - cfg.turn_horizon_m + 1.0) & (np.arange(len(s)) <= last)
    assert (labels[approach] == A[action]).all()
    # ... lane following before the horizon reaches it and once the car has left it.
    before = s < s[first] - cfg.turn_horizon_m - 1.0
    assert before.sum() > 10 and (labels[before] == A["LANEFOLLOW"]).all()
    after = np.arange(len(s)) > last
    known = labels[after] >= 0
    assert known.sum() > 10 and (labels[after][known] == A["LANEFOLLOW"]).all()


def test_a_turn_changing_heading_late_in_the_junction_is_still_a_turn_on_entry():
    # The first metres of a turn are nearly straight: a look-ahead window that ends there sees < 30 deg of
    # heading change. The passage's net heading change labels every frame of it.
    kin, _ = _labels("turn_left")
    short = LabelingConfig(turn_horizon_m=4.0)
    labels = lateral_labels(kin["gps"], kin["theta"], kin["is_junction"], short)
    junction = np.flatnonzero(kin["is_junction"])
    assert (labels[junction] == A["LEFT"]).all()


def test_a_flickering_junction_flag_is_one_passage():
    kin, reference = _labels("turn_right")
    flicker = kin["is_junction"].copy()
    junction = np.flatnonzero(flicker)
    flicker[junction[len(junction) // 2]] = False  # one frame mid-junction reads "not a junction"
    labels = lateral_labels(kin["gps"], kin["theta"], flicker, LabelingConfig())
    np.testing.assert_array_equal(labels, reference)
    # Split in two, each half of the 90 deg turn would turn by less than a 60 deg threshold: STRAIGHT twice.
    whole = lateral_labels(kin["gps"], kin["theta"], flicker, LabelingConfig(turn_heading_deg=60.0))
    split = lateral_labels(kin["gps"], kin["theta"], flicker,
                           LabelingConfig(turn_heading_deg=60.0, junction_merge_gap_m=0.0))
    assert (whole[junction] == A["RIGHT"]).all() and (split[junction] == A["STRAIGHT"]).any()


def _path_from_turns(segments: list[tuple[float, float]], ds: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Local path (x, y) of consecutive (length m, heading change deg) segments, each of constant curvature."""
    rates = np.concatenate([np.full(int(length / ds), np.radians(turn) / length * ds) for length, turn in segments])
    yaw = np.concatenate([[0.0], np.cumsum(rates)])
    return (np.concatenate([[0.0], np.cumsum(np.cos(yaw[:-1]) * ds)]),
            np.concatenate([[0.0], np.cumsum(np.sin(yaw[:-1]) * ds)]))


@pytest.mark.parametrize(("exit_number", "action"), [(1, "RIGHT"), (2, "STRAIGHT"), (3, "LEFT")])
def test_roundabout_exits_read_as_the_turn_they_make(exit_number, action):
    # Right onto the ring (50 deg), counter-clockwise around it, right off it: net -90 / 0 / +90 deg for the
    # first / second / third exit, although every one of them turns right twice.
    net = 90.0 * (exit_number - 2)
    x, y = _path_from_turns([(50.0, 0.0), (10.0, -50.0), (14.0 * exit_number + 6.0, net + 100.0), (10.0, -50.0),
                             (50.0, 0.0)])
    gps, theta = _drive(x, y)
    s = _travelled(gps)
    inside = (s >= 50.0) & (s <= s[-1] - 50.0)
    labels = lateral_labels(gps, theta, inside, LabelingConfig())
    approach = s >= 50.0 - LabelingConfig().turn_horizon_m + 1.0
    assert (labels[approach & (np.arange(len(s)) <= np.flatnonzero(inside)[-1])] == A[action]).all()


@pytest.mark.parametrize(("maneuver", "action"), [("lane_change_left", "CHANGELANELEFT"),
                                                  ("lane_change_right", "CHANGELANERIGHT")])
def test_lane_changes(maneuver, action):
    kin, labels = _labels(maneuver, seed=1)
    cfg = LabelingConfig()
    s = _travelled(kin["gps"])
    start, end = kin["maneuver_start_frame"], kin["maneuver_end_frame"]
    # gt_command marks the change itself (30 m here): its frames are the lane change, start to finish, and so
    # are the frames from which it lies within the planning horizon ...
    assert (labels[start + 10 : end - 10] == A[action]).all()
    ahead = (s >= s[start] - cfg.turn_horizon_m + 3.0) & (np.arange(len(s)) < start)
    assert ahead.sum() > 10 and (labels[ahead] == A[action]).all()
    # ... while the straight road well before and well after it is lane following.
    before = s < s[start] - cfg.turn_horizon_m - 3.0
    assert before.sum() > 10 and (labels[before] == A["LANEFOLLOW"]).all()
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


def test_every_frame_of_a_lane_change_and_its_horizon_is_the_change():
    x, y = _lane_change_road()
    gps, theta = _drive(x, y)
    junction = np.zeros(len(gps), dtype=bool)
    travelled = _travelled(gps)
    frame_at = {u: int(np.searchsorted(travelled, 60.0 + 24.0 * u)) for u in (-0.8, 0.1, 0.5, 0.7, 0.95, 1.1)}
    labels = lateral_labels(gps, theta, junction, LabelingConfig())
    # 19 m before it (within the 20 m horizon), at its start, its straight middle and 95 % of the way across:
    # the same label, although little sideways travel is left ahead late in the change.
    assert all(labels[frame_at[u]] == A["CHANGELANELEFT"] for u in (-0.8, 0.1, 0.5, 0.7, 0.95))
    # Once it is over the car follows its new lane.
    assert labels[frame_at[1.1]] == A["LANEFOLLOW"] and labels[frame_at[1.1] + 15] == A["LANEFOLLOW"]
    # Without merging across the change's straight middle, each half ends tilted: no lane change at all.
    unmerged = lateral_labels(gps, theta, junction, LabelingConfig(lane_change_merge_m=0.0))
    assert not (unmerged == A["CHANGELANELEFT"]).any()


def test_two_lane_changes_to_the_same_side_never_look_like_a_change_back():
    # Left, 20 m straight in the middle lane, left again (the embedded world chains straight pieces like this).
    x, first = _lane_change_road(lead_m=60.0, tail_m=104.0)
    _, second = _lane_change_road(lead_m=104.0, tail_m=60.0)
    gps, theta = _drive(x, first + second)
    junction = np.zeros(len(gps), dtype=bool)
    labels = lateral_labels(gps, theta, junction, LabelingConfig())
    assert not (labels == A["CHANGELANERIGHT"]).any()
    # Both changes (24 m = 40 frames each) keep all their frames.
    travelled = _travelled(gps)
    for start_m in (60.0, 104.0):
        change = slice(*np.searchsorted(travelled, [start_m + 1.0, start_m + 23.0]))
        assert (labels[change] == A["CHANGELANELEFT"]).all()
    # Merged into one stretch (a merge distance longer than the 20 m between them), they would be one change.
    merged = lateral_labels(gps, theta, junction, LabelingConfig(lane_change_merge_m=30.0))
    assert (merged[np.searchsorted(travelled, 94.0)] == A["CHANGELANELEFT"])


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
    s, valid = _travelled(gps), np.ones(len(gps), dtype=bool)
    assert lane_change_segments(gps, theta, s, valid, junction, LabelingConfig()) == []
    allowed = lane_change_segments(gps, theta, s, valid, junction, LabelingConfig(lane_change_outside_junctions=False))
    assert [label for _, _, label in allowed] == [A["CHANGELANELEFT"]]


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
    with pytest.raises(ValueError, match="labeling config: Key 'turn_deg' not in"):
        LabelingConfig.from_config({"turn_deg": 10})
    with pytest.raises(ValueError, match="key lane_change_outside_junctions"):
        LabelingConfig.from_config({"lane_change_outside_junctions": "maybe"})
    with pytest.raises(ValueError, match="'wide'.*key lane_width_m"):
        LabelingConfig.from_config({"lane_width_m": "wide"})
    assert LabelingConfig.from_config({"turn_heading_deg": 45}).turn_heading_deg == 45.0
    assert LabelingConfig.from_config({"lane_change_offset_m": None}).lane_change_threshold_m == 0.5 * 3.5
    assert LabelingConfig.from_config({"lane_change_offset_m": 2}).lane_change_threshold_m == 2.0


def test_the_shipped_yaml_holds_every_knob_with_the_documented_defaults():
    from omegaconf import OmegaConf

    from lad_drive.config import CONF_DIR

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


def test_a_car_waiting_before_its_turn_is_turning_not_unknown():
    # Standing 10 s at a red light 8 m before the junction: no travel within the frame look-ahead, but the turn
    # lies within the planning horizon along the path, so the waiting frames carry it (the route plan agrees).
    kin = route_kinematics("turn_left", np.random.default_rng(0))
    s = _travelled(kin["gps"])
    first = int(np.flatnonzero(kin["is_junction"])[0])
    stop = int(np.searchsorted(s, s[first] - 8.0))
    wait = 100
    gps = np.concatenate([kin["gps"][:stop], np.repeat(kin["gps"][stop : stop + 1], wait, axis=0), kin["gps"][stop:]])
    theta = np.concatenate([kin["theta"][:stop], np.repeat(kin["theta"][stop : stop + 1], wait), kin["theta"][stop:]])
    junction = np.concatenate([kin["is_junction"][:stop], np.zeros(wait, bool), kin["is_junction"][stop:]])
    labels = lateral_labels(gps, theta, junction, LabelingConfig())
    assert (labels[stop : stop + wait] == A["LEFT"]).all()
