"""Contract C2: features and targets of a clip, batching, and the agent's path through the same builder.

The clips here are built by hand following contract C1 exactly (docs/architecture.md), so a newcomer can read
what the reader yields and what the model receives.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from lad_drive.constants import IMAGENET_MEAN, IMAGENET_STD
from lad_drive.data.collate import collate_clips
from lad_drive.data.features import ClipFeatureBuilder, ego_status, scale_about_centre

VIEWS = ("front", "left", "right", "rear", "center")


def word_tokenizer():
    """A real (offline) Hugging Face tokenizer over a small word vocabulary."""
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    words = "turn left right at the next intersection go straight follow lane change to".split()
    vocab = {"[PAD]": 0, "[UNK]": 1, **{w: i + 2 for i, w in enumerate(words)}}
    tok = Tokenizer(models.WordLevel(vocab=vocab, unk_token="[UNK]"))
    tok.pre_tokenizer = pre_tokenizers.Whitespace()
    return PreTrainedTokenizerFast(tokenizer_object=tok, pad_token="[PAD]", unk_token="[UNK]")


def make_clip(num_frames: int = 6, key: str = "town01_route0000_c0000", seed: int = 0, image_size: int = 32) -> dict:
    """A C1 clip dict: every key of the reader contract with consistent shapes."""
    rng = np.random.default_rng(seed)
    t = num_frames
    clip = {
        "key": key,
        "route": "routes_town01_tiny_w0_00_00_00_00_00",
        "town": 1,
        "weather": 0,
        "frame_ids": list(range(0, 2 * t, 2)),
        "instruction": "turn left at the next intersection",
        "instruction_id": 4,
        "notice": None,
        "waypoints": np.cumsum(np.tile([[1.0, 0.1]], (t, 5, 1)), axis=1).astype(np.float32),
        "waypoint_mask": np.ones((t, 5), dtype=bool),
        "lateral_action": np.full(t, 0, dtype=np.int64),
        "longitudinal_action": np.full(t, 2, dtype=np.int64),
        "gt_command": np.full(t, 1, dtype=np.int64),
        "is_junction": np.zeros(t, dtype=bool),
        "speed": np.linspace(2.0, 4.0, t).astype(np.float32),
        "yaw": np.linspace(0.0, 0.5, t).astype(np.float32),
        "yaw_rate": np.full(t, 0.25, dtype=np.float32),
        "target_point": np.tile([[20.0, 3.0]], (t, 1)).astype(np.float32),
        "lidar": [rng.normal(size=(50 + 10 * i, 4)).astype(np.float32) for i in range(t)],
        "actors": [np.array([[8.0, 0.0, 0.0, 4.5, 2.0, 3.0, 0]], dtype=np.float32) for _ in range(t)],
        "light_state": np.full(t, -1, dtype=np.int64),
        "scene_graph": None,
    }
    for view in VIEWS:
        size = image_size if view == "front" else image_size // 2
        clip[f"rgb_{view}"] = rng.integers(0, 256, size=(t, size, size, 3), dtype=np.uint8)
    clip["waypoint_mask"][-1, 3:] = False  # the future runs past the route end
    return clip


def feature_cfg(**overrides):
    base = {
        "cameras": list(VIEWS),
        "image_sizes": {"front": [32, 32], "left": [16, 16], "right": [16, 16], "rear": [16, 16], "center": [16, 16]},
        "lidar_max_points": 64,
        "max_instruction_tokens": 8,
        "max_frames": 40,
        "seed": 0,
        "augment": {"enabled": True, "scale_jitter": [0.95, 1.05]},
    }
    base.update(overrides)
    return OmegaConf.create(base)


def test_feature_shapes_and_normalisation():
    clip = make_clip(num_frames=6)
    builder = ClipFeatureBuilder(feature_cfg(), tokenizer=word_tokenizer())
    f = builder.features(clip)
    assert f["rgb_front"].shape == (6, 3, 32, 32) and f["rgb_left"].shape == (6, 3, 16, 16)
    # ImageNet normalisation: a white pixel maps to (1 - mean) / std per channel.
    white = dict(clip, rgb_front=np.full_like(clip["rgb_front"], 255))
    px = builder.features(white)["rgb_front"][0, :, 0, 0]
    expected = (1 - torch.tensor(IMAGENET_MEAN)) / torch.tensor(IMAGENET_STD)
    assert torch.allclose(px, expected, atol=1e-5)
    assert f["lidar"].shape == (6, 64, 4)
    assert f["lidar_num_points"].tolist() == [50, 60, 64, 64, 64, 64]  # padded / truncated to 64
    assert f["ego_status"].shape == (6, 3) and f["target_point"].shape == (6, 2)
    assert f["frame_mask"].all()
    # "turn left at the next intersection" -> 6 word tokens, none unknown.
    assert f["instruction_ids"].tolist() == [2, 3, 5, 6, 7, 8] and f["instruction_mask"].all()


def test_lidar_padding_keeps_points_and_is_seeded():
    clip = make_clip(num_frames=2)
    builder = ClipFeatureBuilder(feature_cfg(lidar_max_points=100), tokenizer=word_tokenizer())
    a, b = builder.features(clip), builder.features(clip)
    assert torch.equal(a["lidar"], b["lidar"]), "validation / agent features must be deterministic"
    n = int(a["lidar_num_points"][0])
    kept = a["lidar"][0, :n].numpy()
    assert np.allclose(np.sort(kept, axis=0), np.sort(clip["lidar"][0], axis=0))  # a shuffle, nothing lost
    assert not a["lidar"][0, n:].any()


def test_ego_status_is_relative_to_the_window_start():
    e = ego_status([3.0, 4.0, 5.0], [0.3, 0.3 + math.pi / 2, 0.3 - 0.1])
    assert np.allclose(e[:, 0], [3, 4, 5])
    assert np.allclose(e[0, 1:], [0, 1]) and np.allclose(e[1, 1:], [1, 0], atol=1e-6)
    assert np.allclose(e[2, 1:], [math.sin(-0.1), math.cos(-0.1)])
    # Wrap-around: a yaw jump across ±pi is a small change.
    e = ego_status([1, 1], [math.pi - 0.05, -math.pi + 0.05])
    assert np.allclose(e[1, 1:], [math.sin(0.1), math.cos(0.1)], atol=1e-6)


def test_targets_and_end_flag():
    clip = make_clip(num_frames=5)
    t = ClipFeatureBuilder(feature_cfg(), tokenizer=word_tokenizer()).targets(clip)
    assert t["waypoints"].shape == (5, 5, 2) and torch.allclose(t["waypoints"][0, 0], torch.tensor([1.0, 0.1]))
    assert t["waypoint_mask"][-1].tolist() == [True, True, True, False, False]
    assert t["lateral_action"].tolist() == [0] * 5 and t["longitudinal_action"].tolist() == [2] * 5
    assert t["end_flag"].tolist() == [0, 0, 0, 0, 1]


def test_max_frames_truncates_features_and_targets_alike():
    builder = ClipFeatureBuilder(feature_cfg(max_frames=3), tokenizer=word_tokenizer())
    s = builder.sample(make_clip(num_frames=6))
    assert s["features"]["rgb_front"].shape[0] == 3 and s["targets"]["waypoints"].shape[0] == 3
    assert s["targets"]["end_flag"].tolist() == [0, 0, 1]


def test_collate_pads_frames_and_tokens_with_ignorable_values():
    tok = word_tokenizer()
    builder = ClipFeatureBuilder(feature_cfg(), tokenizer=tok)
    short = make_clip(num_frames=3, key="a")
    short["instruction"] = "go straight"
    batch = collate_clips([builder.sample(make_clip(num_frames=5, key="b")), builder.sample(short)], tok.pad_token_id)
    f, t = batch["features"], batch["targets"]
    assert batch["keys"] == ["b", "a"]
    assert f["rgb_front"].shape == (2, 5, 3, 32, 32)
    assert f["frame_mask"].tolist() == [[True] * 5, [True] * 3 + [False] * 2]
    assert f["instruction_ids"].shape == (2, 6) and f["instruction_ids"][1, 2:].eq(tok.pad_token_id).all()
    assert f["instruction_mask"][1].tolist() == [True, True, False, False, False, False]
    assert t["lateral_action"][1].tolist() == [0, 0, 0, -1, -1]  # -1 = ignored by the losses
    assert not t["waypoint_mask"][1, 3:].any() and t["end_flag"][1].tolist() == [0, 0, 1, 0, 0]


def test_scale_jitter_only_in_training():
    clip = make_clip(num_frames=2)
    val = ClipFeatureBuilder(feature_cfg(), tokenizer=word_tokenizer(), train=False)
    assert torch.equal(val.features(clip)["rgb_front"], val.features(clip)["rgb_front"])
    train = ClipFeatureBuilder(feature_cfg(augment={"enabled": True, "scale_jitter": [1.2, 1.2]}),
                               tokenizer=word_tokenizer(), train=True)
    assert not torch.equal(train.features(clip)["rgb_front"], val.features(clip)["rgb_front"])
    # A zoom of exactly 2 keeps the centre: the middle 2x2 block of a 4x4 image fills it.
    img = torch.arange(16.0).view(1, 1, 4, 4)
    zoomed = scale_about_centre(img, 2.0)
    assert zoomed.shape == img.shape and zoomed[0, 0, 1:3, 1:3].mean() == pytest.approx(img[0, 0, 1:3, 1:3].mean())


def test_agent_buffer_goes_through_the_same_builder():
    """The agent's frame buffer and the dataset clip give identical features (no train/test drift)."""
    clip = make_clip(num_frames=4)
    builder = ClipFeatureBuilder(feature_cfg(lidar_max_points=200), tokenizer=word_tokenizer())
    yaw0 = 1.0  # the agent's yaw has an arbitrary reference; only differences matter
    frames = [
        {
            **{f"rgb_{v}": clip[f"rgb_{v}"][i] for v in VIEWS},
            "lidar": clip["lidar"][i],
            "speed": clip["speed"][i],
            "yaw": yaw0 + clip["yaw"][i],
            "target_point": clip["target_point"][i],
        }
        for i in range(4)
    ]
    agent = builder.features_from_frames(frames, clip["instruction"])
    train = collate_clips([builder.sample(clip)])["features"]
    assert agent.keys() == train.keys()
    for k in agent.keys() - {"lidar"}:
        assert torch.allclose(agent[k].float(), train[k].float(), atol=1e-5), k
    # The LiDAR shuffle is seeded per clip key, so compare the point sets (no cloud exceeds 200 points).
    assert torch.equal(agent["lidar"].sort(dim=2).values, train["lidar"].sort(dim=2).values)


def test_vision_tokens_replace_cameras_and_lidar():
    clip = make_clip(num_frames=3)
    clip["vision_tokens"] = np.ones((3, 7, 16), dtype=np.float16)
    f = ClipFeatureBuilder(feature_cfg(), tokenizer=word_tokenizer()).features(clip)
    assert f["vision_tokens"].shape == (3, 7, 16) and "rgb_front" not in f and "lidar" not in f


def test_model_word_tokenizer_is_accepted():
    """The model's own tokenizer (encode_batch interface) tokenises as in the model's tokenizer module."""
    from lad_drive.models.tokenizer import WordTokenizer

    tok = WordTokenizer.from_texts(["turn left at the next intersection"], max_length=16)
    builder = ClipFeatureBuilder(feature_cfg(), tokenizer=tok)
    ids = builder.features(make_clip(num_frames=2))["instruction_ids"]
    assert ids.tolist() == tok.encode("turn left at the next intersection") and builder.pad_token_id == tok.pad_id
