"""Camera and LiDAR preparation: the pure functions the packer and the closed-loop agent share."""

from __future__ import annotations

import numpy as np
import pytest

from lad_drive.data.frames import ego_to_lmdrive_lidar
from lad_drive.data.sensors import CameraSizes, merge_lidar, prepare_rgb_full, prepare_views, split_rgb_full


def _stack(h=600, w=800):
    views = [np.full((h, w, 3), v, np.uint8) for v in (10, 20, 30, 40)]  # front, left, right, rear
    return np.concatenate(views, axis=0)


def test_rgb_full_is_split_top_to_bottom_front_left_right_rear():
    views = split_rgb_full(_stack())
    assert [int(views[v][0, 0, 0]) for v in ("front", "left", "right", "rear")] == [10, 20, 30, 40]
    assert views["front"].shape == (600, 800, 3)
    with pytest.raises(ValueError):
        split_rgb_full(np.zeros((601, 800, 3), np.uint8))


def test_paper_sizes_for_800x600_cameras():
    out = prepare_rgb_full(_stack())
    assert out["front"].shape == (224, 224, 3)
    assert all(out[v].shape == (128, 128, 3) for v in ("left", "right", "rear", "center"))
    assert int(out["rear"][0, 0, 0]) == 40


def test_center_view_is_a_zoom_of_the_raw_front():
    front = np.zeros((600, 800, 3), np.uint8)
    front[300 - 64 : 300 + 64, 400 - 64 : 400 + 64] = 255  # exactly the 128x128 centre of the raw front
    views = {"front": front, "left": front, "right": front, "rear": front}
    out = prepare_views(views)
    assert out["center"].min() == 255  # the whole centre view is the bright square (128 of 800 px)
    assert out["front"].mean() < 60  # the resized front shows it small


def test_small_raw_images_and_configured_sizes_work():
    sizes = CameraSizes.from_config({"front_resize": [85, 64], "front_crop": 64, "side_resize": [43, 32],
                                     "side_crop": 32, "center_size": 32})
    out = prepare_rgb_full(_stack(150, 200), sizes)
    assert out["front"].shape == (64, 64, 3) and out["left"].shape == (32, 32, 3) and out["center"].shape == (32, 32, 3)
    with pytest.raises(ValueError, match="larger than"):
        CameraSizes.from_config({"front_crop": 400})
    with pytest.raises(ValueError, match="cameras config: Key 'front_size' not in 'CameraSizes'"):
        CameraSizes.from_config({"front_size": 3})


def test_lidar_merge_removes_ego_points_and_converts_to_ego_axes():
    ego_points = np.array([[10.0, 5.0, -1.0, 0.5],   # front-left landmark
                           [0.5, -0.5, -2.0, 1.0],   # on the ego vehicle
                           [-20.0, 0.0, 0.0, 0.1]])  # behind
    raw = ego_to_lmdrive_lidar(ego_points).astype(np.float16)
    odd = ego_to_lmdrive_lidar(np.array([[0.0, 30.0, 1.0, 0.2], [np.nan, 0, 0, 0]])).astype(np.float16)
    merged = merge_lidar(raw, odd)
    assert merged.dtype == np.float32 and merged.shape == (3, 4)  # ego point and NaN row dropped
    np.testing.assert_allclose(merged[0], [10.0, 5.0, -1.0, 0.5], atol=0.01)
    np.testing.assert_allclose(merged[-1], [0.0, 30.0, 1.0, 0.2], atol=0.01)  # lidar_odd[t-1] is appended
    assert merge_lidar(raw, None).shape == (2, 4)  # the route's first frame has no previous odd sweep
