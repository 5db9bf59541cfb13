"""The mode-averaging failure rate on hand-made crossroads: left / straight / right futures of one scene."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lad_drive.reproduce.mode_averaging import classify_prediction, distance_to_convex_hull, mode_averaging_rates
from lad_drive.reproduce.multimodal import scene_cases


def _traj(end_x: float, end_y: float) -> np.ndarray:
    """A straight-line future from the ego to (end_x, end_y) (ego frame, y left), 5 waypoints."""
    return np.linspace([end_x / 5, end_y / 5], [end_x, end_y], 5)


# Ego frame: x forward, y left. Left turn ends up-left, right turn ends up-right.
LEFT, STRAIGHT, RIGHT = _traj(10.0, 10.0), _traj(20.0, 0.0), _traj(10.0, -10.0)
MODES = np.stack([LEFT, STRAIGHT, RIGHT])


def test_distance_to_convex_hull_is_zero_inside_and_euclidean_outside():
    triangle = [[0, 0], [4, 0], [0, 4]]
    assert distance_to_convex_hull([1, 1], triangle) == 0.0
    assert distance_to_convex_hull([4, 0], triangle) == 0.0  # a vertex is in the hull
    assert distance_to_convex_hull([-3, 0], triangle) == pytest.approx(3.0)
    assert distance_to_convex_hull([3, 3], triangle) == pytest.approx(math.sqrt(2))  # to the hypotenuse
    # Two modes: the hull is the segment between their endpoints.
    assert distance_to_convex_hull([5, 1], [[0, 0], [10, 0]]) == pytest.approx(1.0)
    assert distance_to_convex_hull([13, 4], [[0, 0], [10, 0]]) == pytest.approx(5.0)


def test_averaging_left_and_right_is_the_failure_the_metric_counts():
    average = (LEFT + RIGHT) / 2  # regression to the mean: ends at (10, 0), between the turns, on no mode
    assert classify_prediction(average, MODES, instructed=0, far_m=2.0, hull_tolerance_m=1.0) == "averaged"


def test_the_other_outcomes():
    assert classify_prediction(LEFT + 0.5, MODES, 0, 2.0, 1.0) == "instructed"
    assert classify_prediction(RIGHT, MODES, 0, 2.0, 1.0) == "other_mode"  # a committed, wrong choice
    behind = _traj(-5.0, 0.0)  # far from every mode and outside their hull
    assert classify_prediction(behind, MODES, 0, 2.0, 1.0) == "off_mode"
    with pytest.raises(ValueError, match="out of range"):
        classify_prediction(LEFT, MODES, 3, 2.0, 1.0)


def test_rates_sum_to_one_and_nan_without_cases():
    cases = [((LEFT + RIGHT) / 2, MODES, 0), (LEFT, MODES, 0), (STRAIGHT, MODES, 1), (RIGHT, MODES, 1)]
    result = mode_averaging_rates(cases, far_m=2.0, hull_tolerance_m=1.0)
    assert result["count"] == 4
    assert result["counts"] == {"instructed": 2, "other_mode": 1, "averaged": 1, "off_mode": 0}
    assert result["mode_averaging_rate"] == pytest.approx(0.25)
    assert sum(result["rates"].values()) == pytest.approx(1.0)
    assert math.isnan(mode_averaging_rates([], 2.0, 1.0)["mode_averaging_rate"])


def test_scene_cases_align_a_triplet_by_source_frame():
    """Three clips of one scene (turns L/S/R); frames are matched by source frame id, masked futures skipped."""
    scenes = {"route_L": ("0_000", "L"), "route_S": ("0_000", "S"), "route_R": ("0_000", "R")}
    clips, predictions = [], {}
    for route, future in (("route_L", LEFT), ("route_S", STRAIGHT), ("route_R", RIGHT)):
        mask = np.ones((2, 5), dtype=bool)
        if route == "route_R":
            mask[1, -1] = False  # frame 12 of the right turn runs past the route end
        clips.append({"key": route + "_c0", "route": route, "frame_ids": [10, 12],
                      "waypoints": np.stack([future, future]), "waypoint_mask": mask})
        predictions[route + "_c0"] = np.stack([(LEFT + RIGHT) / 2, future])
    cases = scene_cases(clips, predictions, scenes)
    # Frame 10: three modes, three cases; frame 12: only L and S are valid, two cases.
    assert len(cases) == 5
    assert sorted(len(modes) for _, modes, _ in cases) == [2, 2, 3, 3, 3]
    rates = mode_averaging_rates(cases, far_m=2.0, hull_tolerance_m=1.0)
    assert rates["counts"]["averaged"] == 3 and rates["counts"]["instructed"] == 2


def test_scene_cases_match_neighbouring_frames_and_skip_the_shared_approach():
    """Turn clips starting one source frame apart still pair up; moments whose futures coincide are not scored."""
    scenes = {"route_L": ("0_001", "L"), "route_R": ("0_001", "R")}
    approach = _traj(10.0, 0.0)
    clips = [
        {"key": "L", "route": "route_L", "frame_ids": [1, 5], "waypoints": np.stack([approach, LEFT]),
         "waypoint_mask": np.ones((2, 5), dtype=bool)},
        {"key": "R", "route": "route_R", "frame_ids": [2, 4], "waypoints": np.stack([approach, RIGHT]),
         "waypoint_mask": np.ones((2, 5), dtype=bool)},
    ]
    predictions = {"L": np.stack([approach, LEFT]), "R": np.stack([approach, (LEFT + RIGHT) / 2])}
    assert scene_cases(clips, predictions, scenes, frame_tolerance=0) == []  # frames 1/2 and 5/4 never coincide
    cases = scene_cases(clips, predictions, scenes, frame_tolerance=1, min_mode_separation_m=4.0)
    assert len(cases) == 2  # only frames 5/4, where the turns have diverged (endpoints 20 m apart)
    assert mode_averaging_rates(cases, 2.0, 1.0)["counts"] == {"instructed": 1, "other_mode": 0, "averaged": 1,
                                                              "off_mode": 0}


def test_long_clips_are_cut_into_windows_of_the_trained_length():
    from lad_drive.reproduce.multimodal import clip_windows

    clip = {"key": "k", "route": "r", "instruction": "turn left", "frame_ids": list(range(0, 10, 2)),
            "waypoints": np.zeros((5, 5, 2)), "lidar": [np.zeros((3, 4))] * 5, "notice": None}
    windows = clip_windows(clip, max_frames=2)
    assert [w["key"] for w in windows] == ["k_w0", "k_w1", "k_w2"]
    assert [w["frame_ids"] for w in windows] == [[0, 2], [4, 6], [8]]
    assert windows[2]["waypoints"].shape == (1, 5, 2) and len(windows[1]["lidar"]) == 2
    assert all(w["instruction"] == "turn left" and w["route"] == "r" for w in windows)
