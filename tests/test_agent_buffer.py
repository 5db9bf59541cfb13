"""The agent's frame buffer reproduces the training window: 0.2 s spacing, <= 40 frames, yaw reference = oldest.

One buffer holds tokens, speed, yaw, target point and time together, so trimming and instruction resets can
never misalign them (upstream quirk #8), and the ego status the model sees is computed by the *training*
feature builder from the buffer (quirk #6).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lad_drive.agent.frame_buffer import BufferEntry, FrameBuffer
from lad_drive.data.features import ClipFeatureBuilder
from lad_drive.errors import ConfigError
from lad_drive.models.tokenizer import WordTokenizer

TOKENS, CHANNELS = 3, 4


def _entry(t: float, yaw: float = 0.0, speed: float = 1.0) -> BufferEntry:
    return BufferEntry(torch.full((TOKENS, CHANNELS), t), speed, yaw, np.array([10.0, 0.0], np.float32), t)


def test_frames_are_committed_every_interval_and_the_newest_tick_is_last():
    buffer = FrameBuffer(max_frames=40, frame_interval_s=0.2)
    committed = [buffer.push(_entry(round(0.05 * i, 2))) for i in range(6)]  # 20 Hz ticks 0 .. 0.25 s
    assert committed == [True, False, False, False, True, False]
    # Committed frames 0.0 and 0.2 s, then the provisional newest tick 0.25 s (replaced at every tick).
    assert buffer.timestamps().tolist() == [0.0, 0.2, 0.25]
    assert [e.provisional for e in buffer.entries] == [False, False, True]


def test_window_is_trimmed_to_forty_frames_together():
    buffer = FrameBuffer(max_frames=40, frame_interval_s=0.2)
    for i in range(60):
        buffer.push(_entry(0.2 * i, yaw=0.01 * i))
    entries = buffer.entries
    assert len(entries) == 40
    assert entries[0].timestamp == pytest.approx(0.2 * 20)
    # Every field of an entry moved together: tokens, yaw and time still belong to the same tick.
    assert all(float(e.vision_tokens[0, 0]) == pytest.approx(e.timestamp) for e in entries)
    assert entries[0].yaw == pytest.approx(0.2)


def test_reset_forgets_everything_and_time_must_not_go_backwards():
    buffer = FrameBuffer(max_frames=40, frame_interval_s=0.2)
    buffer.push(_entry(1.0))
    with pytest.raises(ValueError, match="backwards"):
        buffer.push(_entry(0.4))
    buffer.reset()
    assert len(buffer) == 0
    assert buffer.push(_entry(0.4))


def test_bad_buffer_config():
    with pytest.raises(ConfigError, match="max_frames"):
        FrameBuffer(max_frames=0, frame_interval_s=0.2)


def test_ego_status_from_the_buffer_equals_the_training_clip():
    tokenizer = WordTokenizer.from_texts(["turn left at the next intersection"], max_length=16)
    builder = ClipFeatureBuilder({"max_frames": 40}, tokenizer=tokenizer)
    buffer = FrameBuffer(max_frames=40, frame_interval_s=0.2)
    speeds = np.linspace(0.0, 5.0, 45)
    yaws = np.linspace(0.3, 1.2, 45)
    for i in range(45):
        buffer.push(_entry(0.2 * i, yaw=float(yaws[i]), speed=float(speeds[i])))
    agent_features = builder.features_from_frames(buffer.frames(), "turn left at the next intersection")

    # The training clip covering the same 40 frames (the last 40 ticks): yaw relative to its first frame.
    clip = {"speed": speeds[5:], "yaw": yaws[5:], "target_point": np.tile([10.0, 0.0], (40, 1)),
            "vision_tokens": np.stack([e.vision_tokens.numpy() for e in buffer.entries]),
            "instruction": "turn left at the next intersection"}
    train_features = builder.features(clip)
    assert torch.allclose(agent_features["ego_status"][0], train_features["ego_status"])
    # The reference is the oldest buffered frame: its Δyaw is 0, the newest is yaw[44] - yaw[5].
    ego = agent_features["ego_status"][0]
    assert ego[0, 1] == pytest.approx(0.0) and ego[0, 2] == pytest.approx(1.0)
    assert float(torch.atan2(ego[-1, 1], ego[-1, 2])) == pytest.approx(yaws[44] - yaws[5], abs=1e-5)
    assert agent_features["vision_tokens"].shape == (1, 40, TOKENS, CHANNELS)
