"""Yaw-rotation augmentation (lad_drive/data/yaw_rotation.py): the same drive seen from a car turned by δ.

Contracts: a car turned left sees what was ahead to its right — in the LiDAR, the targets and the cameras (by the
exact rotation homography, a shift of f·tan δ at the image centre); labels and the ego yaw (relative to the clip's start)
are unchanged; turning back gives the clip again; feature-cache clips take the cached tokens of the offset; only
training rotates, at the configured rate."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from lad_drive.constants import LATERAL_ACTION_INDEX as A
from lad_drive.data.features import ClipFeatureBuilder, ego_status
from lad_drive.data.sensors import CameraSizes
from lad_drive.data.yaw_rotation import (
    YAW_TOKENS,
    rotate_clip,
    rotate_images,
    rotate_xy,
    view_focal_lengths,
    yaw_offsets,
)
from lad_drive.errors import ConfigError

DELTA = math.radians(8.0)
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


def test_a_point_ahead_is_to_the_right_of_a_car_turned_left():
    np.testing.assert_allclose(rotate_xy(np.array([10.0, 0.0]), DELTA), [10 * math.cos(DELTA), -10 * math.sin(DELTA)])
    lidar = np.array([[10.0, 0.0, 1.5, 0.7]], np.float32)  # (x, y, z, intensity): z and intensity stay
    out = rotate_xy(lidar, DELTA)
    assert out[0, 1] < 0 and out[0, 2] == 1.5 and out[0, 3] == pytest.approx(0.7)
    np.testing.assert_allclose(rotate_xy(out, -DELTA), lidar, atol=1e-6)


def test_focal_lengths_follow_the_packed_views():
    """The embedded pack (85 px wide front resize, 43 px sides, a 16 % centre crop) of 100° cameras."""
    f = view_focal_lengths(CameraSizes((85, 64), 64, (43, 32), 32, 0.16, 32), 100.0)
    tan50 = math.tan(math.radians(50.0))
    assert f["front"] == pytest.approx(42.5 / tan50) and f["left"] == f["rear"] == pytest.approx(21.5 / tan50)
    assert f["center"] == pytest.approx(32 / (2 * 0.16 * tan50))
    with pytest.raises(ConfigError, match="camera_fov_deg"):
        view_focal_lengths(CameraSizes(), 180.0)


def test_what_was_ahead_moves_right_by_f_tan_delta():
    focal = 35.66
    image = np.zeros((1, 64, 64, 3), np.uint8)
    image[:, :, 31:33] = 255  # a vertical line at the principal point (x = 31.5)
    rotated = rotate_images(image, DELTA, focal)
    column = float(np.average(np.arange(64), weights=rotated[0, 32, :, 0].astype(float)))
    assert column == pytest.approx(31.5 + focal * math.tan(DELTA), abs=0.3)
    back = rotate_images(rotated, -DELTA, focal)
    np.testing.assert_allclose(back[0, 8:56, 12:52].astype(float), image[0, 8:56, 12:52].astype(float), atol=40)


def test_a_rotated_clip_turns_sensors_and_targets_together():
    clip = sensor_clip(np.random.default_rng(0))
    focal = {v: 3.0 for v in ("front", "left", "right", "rear", "center")}
    r = rotate_clip(clip, DELTA, focal)
    for name in ("waypoints", "target_point", "route_ahead"):
        np.testing.assert_allclose(r[name], rotate_xy(clip[name], DELTA), atol=1e-6)
        np.testing.assert_allclose(np.linalg.norm(r[name], axis=-1), np.linalg.norm(clip[name], axis=-1), atol=1e-5)
    np.testing.assert_allclose(r["lidar"][0][:, :2], rotate_xy(clip["lidar"][0], DELTA)[:, :2], atol=1e-6)
    np.testing.assert_allclose(r["actors"][0][0, 2], clip["actors"][0][0, 2] - DELTA, atol=1e-6)
    # The yaw is relative to the clip's first frame and the turn is the same on every frame: the ego motion the model
    # reads and the manoeuvre are the same drive's.
    np.testing.assert_array_equal(r["yaw"], clip["yaw"])
    np.testing.assert_allclose(ego_status(r["speed"], r["yaw"]), ego_status(clip["speed"], clip["yaw"]), atol=1e-6)
    np.testing.assert_array_equal(r["lateral_action"], clip["lateral_action"])
    assert r["instruction"] == clip["instruction"] and r["rgb_front"].shape == clip["rgb_front"].shape
    back = rotate_clip(r, -DELTA, focal)
    np.testing.assert_allclose(back["waypoints"], clip["waypoints"], atol=1e-5)


def test_a_rotated_window_carries_its_angle_as_the_heading_target():
    """``model.heading_head`` learns the window's rotation: the targets carry δ on every frame, 0 when unrotated."""
    clip = sensor_clip(np.random.default_rng(0))
    focal = {v: 3.0 for v in ("front", "left", "right", "rear", "center")}
    builder = ClipFeatureBuilder(features_cfg(0.0), train=True)
    plain = builder.targets(clip)["heading_offset"]
    turned = builder.targets(rotate_clip(clip, DELTA, focal))["heading_offset"]
    assert plain.dtype == torch.float32 and plain.abs().max() == 0
    assert turned.shape == plain.shape and torch.allclose(turned, torch.full_like(turned, DELTA))
    assert rotate_clip(rotate_clip(clip, DELTA, focal), -DELTA, focal)["yaw_offset"] == pytest.approx(0.0)


def test_feature_clips_take_the_cached_tokens_of_their_offset():
    tokens = np.zeros((3, 4, 8), np.float16)
    clip = {"speed": np.ones(3), "yaw": np.zeros(3), "vision_tokens": tokens}
    with pytest.raises(ConfigError, match="without its rotated"):
        rotate_clip(clip, DELTA, None, token_index=0)
    cached = np.stack([tokens + 1, tokens + 2])
    out = rotate_clip({**clip, YAW_TOKENS: cached}, DELTA, None, token_index=1)
    np.testing.assert_array_equal(out["vision_tokens"], tokens + 2)


def features_cfg(p: float, offsets=(-8.0, 8.0)) -> dict:
    return {"cameras": ["front"], "max_frames": 3,
            "augment": {"enabled": False, "yaw": {"probability": p, "offsets_deg": list(offsets), "camera_fov_deg": 100}}}


def test_only_training_rotates_at_the_configured_rate():
    clip = sensor_clip(np.random.default_rng(3))
    sizes = CameraSizes((6, 4), 4, (6, 4), 4, 0.5, 4)
    gen = torch.Generator().manual_seed(0)
    assert ClipFeatureBuilder(features_cfg(1.0), train=False, camera_sizes=sizes).maybe_rotate(clip, gen) is clip
    assert ClipFeatureBuilder(features_cfg(0.0), train=True, camera_sizes=sizes).maybe_rotate(clip, gen) is clip
    half = ClipFeatureBuilder(features_cfg(0.5), train=True, camera_sizes=sizes)
    drawn = [half.maybe_rotate(clip, gen) for _ in range(400)]
    rotated = [d for d in drawn if d is not clip]
    assert 0.4 < len(rotated) / len(drawn) < 0.6
    # Both offsets are drawn: seen from a car turned left the target point moves right, turned right it moves left.
    turn = np.arctan2(clip["target_point"][0, 1], clip["target_point"][0, 0])
    sides = {float(np.sign(turn - np.arctan2(d["target_point"][0, 1], d["target_point"][0, 0]))) for d in rotated}
    assert sides == {-1.0, 1.0}
    assert yaw_offsets(features_cfg(0.0)) == () and yaw_offsets(features_cfg(0.3)) == (-8.0, 8.0)
    with pytest.raises(ConfigError, match="offsets_deg"):
        yaw_offsets(features_cfg(0.5, offsets=(0.0,)))
    with pytest.raises(ConfigError, match="probability"):
        yaw_offsets(features_cfg(1.5))

