"""Which frames of a clip carry a loss: the frames the agent predicts at closed-loop time.

The closed-loop agent predicts at every frame of an instruction from the window of (up to ``max_frames``) frames
that ends there, so training draws one window per clip ending at a uniformly drawn frame (``random_end``), and
evaluation covers every frame exactly once (``chunks``). ``head`` is the old behaviour: the first frames only.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from lad_drive.data.features import ClipFeatureBuilder, window_clip
from lad_drive.errors import ConfigError
from tests.test_training_features import make_clip, word_tokenizer


def _builder(window: str, train: bool, max_frames: int = 4) -> ClipFeatureBuilder:
    key = "train_window" if train else "eval_window"
    cfg = OmegaConf.create({"max_frames": max_frames, "lidar_max_points": 64, key: window})
    return ClipFeatureBuilder(cfg, word_tokenizer(), train=train)


def test_training_windows_end_anywhere_in_the_clip_so_every_frame_is_trained():
    builder, clip = _builder("random_end", train=True), make_clip(num_frames=10)
    gen = torch.Generator().manual_seed(0)
    spans = [builder.windows(clip, gen)[0] for _ in range(400)]
    ends = {end for _, end in spans}
    assert ends == set(range(1, 11))  # the window may end at every frame, the last one included
    assert all(end - start == min(4, end) for start, end in spans)  # as long as the agent's history allows
    covered = np.zeros(10)
    for start, end in spans:
        covered[start:end] += 1
    assert covered.min() > 0.2 * covered.max()  # the tail is trained too, not only the approach


def test_evaluation_windows_cover_every_frame_once_and_end_at_the_clip_end():
    builder = _builder("chunks", train=False)
    assert builder.windows(make_clip(num_frames=10)) == [(0, 2), (2, 6), (6, 10)]
    assert builder.windows(make_clip(num_frames=3)) == [(0, 3)]


def test_head_keeps_the_first_frames_only():
    assert _builder("head", train=True).windows(make_clip(num_frames=10)) == [(0, 4)]


def test_a_window_is_the_clip_cut_in_time_and_its_ego_status_starts_at_the_window():
    clip = make_clip(num_frames=6)
    window = window_clip(clip, 2, 5)
    assert len(window["speed"]) == 3 and len(window["lidar"]) == 3 and window["frame_ids"] == clip["frame_ids"][2:5]
    assert window["instruction"] == clip["instruction"] and window["key"] == clip["key"]
    np.testing.assert_array_equal(window["waypoints"], clip["waypoints"][2:5])
    features = _builder("head", train=False).features(window)
    # Δyaw is measured from the window's first frame, as the agent measures it from its buffer's oldest frame.
    assert features["ego_status"][0, 1] == pytest.approx(0.0) and features["ego_status"][0, 2] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="outside"):
        window_clip(clip, 4, 7)


def test_unknown_window_policies_are_config_errors():
    with pytest.raises(ConfigError, match="train_window"):
        _builder("chunks", train=True)  # one sample per clip and step in training
    with pytest.raises(ConfigError, match="eval_window"):
        _builder("tail", train=False)
