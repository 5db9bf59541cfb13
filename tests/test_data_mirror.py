"""Mirror augmentation (lad_drive/data/mirror.py): a mirrored clip is the same drive with left and right swapped in
every part — sensors, ego motion, targets, labels and the instruction — and mirroring twice gives the clip back.
Training draws it per window with ``data.features.augment.mirror_probability``; validation never mirrors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lad_drive.constants import LATERAL_ACTION_INDEX as A
from lad_drive.data.features import ClipFeatureBuilder
from lad_drive.data.mirror import MIRRORED_TOKENS, mirror_clip, mirror_instruction, mirror_lateral
from lad_drive.errors import ConfigError

T = 3


def sensor_clip(rng: np.random.Generator) -> dict:
    return {
        "key": "c0", "instruction": "Turn left at the next intersection, then keep right.",
        "speed": np.full(T, 5.0, np.float32), "yaw": np.array([0.0, 0.1, 0.25], np.float32),
        "yaw_rate": np.array([0.5, 1.0, 1.5], np.float32),
        "waypoints": rng.normal(size=(T, 5, 2)).astype(np.float32),
        "waypoint_mask": np.ones((T, 5), bool),
        "target_point": rng.normal(size=(T, 2)).astype(np.float32),
        "route_ahead": rng.normal(size=(T, 5, 2)).astype(np.float32),
        "lateral_action": np.array([A["LEFT"], A["CHANGELANERIGHT"], -1]),
        "gt_command": np.array([1, 6, -1]),  # CARLA RoadOption: LEFT, CHANGELANERIGHT, VOID
        "light_state": np.array([0, 1, 2]),
        **{f"rgb_{v}": rng.integers(0, 255, size=(T, 4, 6, 3), dtype=np.uint8)
           for v in ("front", "left", "right", "rear", "center")},
        "lidar": [rng.normal(size=(7, 4)).astype(np.float32) for _ in range(T)],
        "actors": [np.array([[10.0, 2.0, 0.3, 4.5, 2.0, 3.0, 0.0]], np.float32)] * T,
    }


def test_labels_words_and_roadoptions_swap_sides():
    labels = np.array([A["LEFT"], A["RIGHT"], A["STRAIGHT"], A["LANEFOLLOW"], A["CHANGELANELEFT"], A["CHANGELANERIGHT"], -1])
    assert mirror_lateral(labels).tolist() == [A["RIGHT"], A["LEFT"], A["STRAIGHT"], A["LANEFOLLOW"],
                                               A["CHANGELANERIGHT"], A["CHANGELANELEFT"], -1]
    assert mirror_instruction("Right turn ahead, then keep LEFT") == "Left turn ahead, then keep RIGHT"
    clip = mirror_clip(sensor_clip(np.random.default_rng(0)))
    assert clip["gt_command"].tolist() == [2, 5, -1]


def test_sensors_and_targets_change_side():
    clip = sensor_clip(np.random.default_rng(1))
    m = mirror_clip(clip)
    np.testing.assert_array_equal(m["waypoints"][..., 0], clip["waypoints"][..., 0])
    np.testing.assert_array_equal(m["waypoints"][..., 1], -clip["waypoints"][..., 1])
    np.testing.assert_array_equal(m["target_point"][..., 1], -clip["target_point"][..., 1])
    np.testing.assert_array_equal(m["yaw"], -clip["yaw"])
    # The left camera of the mirrored drive sees what the right camera saw, flipped; the front flips in place.
    np.testing.assert_array_equal(m["rgb_left"], clip["rgb_right"][:, :, ::-1])
    np.testing.assert_array_equal(m["rgb_front"], clip["rgb_front"][:, :, ::-1])
    np.testing.assert_array_equal(m["lidar"][0][:, 1], -clip["lidar"][0][:, 1])
    np.testing.assert_array_equal(m["lidar"][0][:, [0, 2, 3]], clip["lidar"][0][:, [0, 2, 3]])
    assert m["actors"][0][0, 1] == -2.0 and m["actors"][0][0, 2] == pytest.approx(-0.3)
    assert m["instruction"] == "Turn right at the next intersection, then keep left."
    np.testing.assert_array_equal(m["light_state"], clip["light_state"])
    np.testing.assert_array_equal(clip["yaw"], np.array([0.0, 0.1, 0.25], np.float32))  # the input is not modified


def test_mirroring_twice_is_the_identity():
    clip = sensor_clip(np.random.default_rng(2))
    back = mirror_clip(mirror_clip(clip))
    assert back.keys() == clip.keys()
    for key, value in clip.items():
        if isinstance(value, list):
            for a, b in zip(value, back[key]):
                np.testing.assert_array_equal(a, b)
        elif isinstance(value, np.ndarray):
            np.testing.assert_array_equal(value, back[key], err_msg=key)
        else:
            assert back[key] == value


def test_feature_clips_swap_in_the_cached_mirrored_tokens():
    tokens = np.zeros((T, 4, 8), np.float16)
    clip = {"speed": np.ones(T), "yaw": np.zeros(T), "vision_tokens": tokens}
    with pytest.raises(ConfigError, match="without mirrored tokens"):
        mirror_clip(clip)
    m = mirror_clip({**clip, MIRRORED_TOKENS: tokens + 1})
    np.testing.assert_array_equal(m["vision_tokens"], tokens + 1)
    np.testing.assert_array_equal(m[MIRRORED_TOKENS], tokens)


def features_cfg(p: float) -> dict:
    return {"cameras": ["front"], "max_frames": T, "augment": {"enabled": False, "mirror_probability": p}}


def test_only_training_mirrors_at_the_configured_rate():
    clip = sensor_clip(np.random.default_rng(3))
    gen = torch.Generator().manual_seed(0)
    assert ClipFeatureBuilder(features_cfg(1.0), train=False).maybe_mirror(clip, gen) is clip
    assert ClipFeatureBuilder(features_cfg(0.0), train=True).maybe_mirror(clip, gen) is clip
    always = ClipFeatureBuilder(features_cfg(1.0), train=True).maybe_mirror(clip, gen)
    assert always["instruction"].startswith("Turn right")
    half = ClipFeatureBuilder(features_cfg(0.5), train=True)
    draws = [half.maybe_mirror(clip, gen) is not clip for _ in range(400)]
    assert 0.4 < np.mean(draws) < 0.6
    with pytest.raises(ConfigError, match="mirror_probability"):
        ClipFeatureBuilder(features_cfg(1.5), train=True)


def test_mirrored_clips_can_teach_the_action_head_only():
    clip = sensor_clip(np.random.default_rng(4))
    assert not mirror_clip(clip, supervise_trajectory=False)["waypoint_mask"].any()
    assert mirror_clip(clip)["waypoint_mask"].all()
    cfg = features_cfg(1.0)
    cfg["augment"]["mirror_trajectories"] = False
    builder = ClipFeatureBuilder(cfg, train=True)
    mirrored = builder.maybe_mirror(clip, torch.Generator().manual_seed(0))
    assert not mirrored["waypoint_mask"].any() and mirrored["lateral_action"][0] == A["RIGHT"]


def test_clips_whose_side_is_not_in_the_words_are_not_mirrored():
    """A roundabout exit ("third exit" under LEFT) would become RIGHT with the same words: never mirrored."""
    from lad_drive.data.mirror import mirrorable

    clip = sensor_clip(np.random.default_rng(5))
    assert mirrorable(clip)
    roundabout = {**clip, "instruction": "Use the third exit of the roundabout.",
                  "lateral_action": np.array([A["LANEFOLLOW"], A["LEFT"], A["LEFT"]])}
    assert not mirrorable(roundabout)
    assert mirrorable({**roundabout, "lateral_action": np.array([A["LANEFOLLOW"], A["STRAIGHT"], -1])})
    builder = ClipFeatureBuilder(features_cfg(1.0), train=True)
    assert builder.maybe_mirror(roundabout, torch.Generator().manual_seed(0)) is roundabout
