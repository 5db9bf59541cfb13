"""Meta-action labels from the expert trajectory on clear manoeuvres with known geometry."""

from __future__ import annotations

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
    start = kin["maneuver_start_frame"]
    # The whole change (30 m) lies within the 40 m look-ahead just before it starts.
    assert (labels[start - 10 : start] == A[action]).all()
    other = A["CHANGELANERIGHT"] if action == "CHANGELANELEFT" else A["CHANGELANELEFT"]
    assert not (labels == other).any()
    assert not (labels == A["LEFT"]).any() and not (labels == A["RIGHT"]).any()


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


def test_labeling_config_rejects_unknown_keys():
    with pytest.raises(ValueError, match="unknown key"):
        LabelingConfig.from_config({"turn_deg": 10})
    assert LabelingConfig.from_config({"turn_heading_deg": 45}).turn_heading_deg == 45.0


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
