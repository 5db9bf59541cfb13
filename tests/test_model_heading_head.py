"""Heading correction (``model.heading_head``, lad_drive/models/heading_head.py; not in the paper).

Contracts: the head reads δ̂ — how far the car is turned left of the expert's heading — from the frame's vision tokens
and is trained on the yaw augmentation's angle; the trajectory heads learn the expert's path in the expert's own
heading (a rotated window's targets turned back by δ), so a window and its rotated copy give the decoder the same
target; at inference every mode is turned by the clamped δ̂ (R(−δ̂)·p, as the rotated window's targets are); the
switch needs rotated windows to learn from."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from test_model_support import one_torch_thread, random_batch, tiny_model  # noqa: F401

from lad_drive.config import compose
from lad_drive.data.yaw_rotation import rotate_xy
from lad_drive.errors import ConfigError
from lad_drive.models.heading_head import turn_points
from lad_drive.training.fit import check_heading_head

ON = ["model.heading_head.enabled=true"]


def test_turn_points_is_the_torch_twin_of_the_augmentation():
    points = np.random.default_rng(0).normal(size=(3, 4, 5, 2)).astype(np.float32)
    delta = np.array([0.1, -0.14, 0.0], np.float32)
    turned = turn_points(torch.from_numpy(points), torch.from_numpy(delta)).numpy()
    for i, d in enumerate(delta):
        np.testing.assert_allclose(turned[i], rotate_xy(points[i], float(d)), atol=1e-6)


def test_the_head_is_off_by_default_and_its_loss_appears_when_on():
    assert tiny_model().heading_head is None
    model = tiny_model(ON)
    features, targets = random_batch(model)
    targets["heading_offset"] = torch.full(targets["end_flag"].shape, math.radians(8.0))
    losses = model.training_loss(features, targets, lambda_action=1.0)
    assert losses["loss_heading"] > 0 and torch.isfinite(losses["loss"])
    losses["loss"].backward()
    assert model.heading_head.mlp[0].weight.grad.abs().sum() > 0
    del targets["heading_offset"]
    with pytest.raises(ValueError, match="heading_offset"):
        model.training_loss(features, targets, lambda_action=1.0)


def test_a_rotated_window_gives_the_decoder_the_expert_heading_target():
    """The same frames, once plain and once with the targets seen from a car turned by 8°: the trajectory losses
    are equal (the head's own loss is what differs)."""
    model = tiny_model(ON)
    features, targets = random_batch(model)
    delta = math.radians(8.0)
    turned = {**targets, "heading_offset": torch.full(targets["end_flag"].shape, delta),
              "waypoints": turn_points(targets["waypoints"].flatten(0, 1), torch.full((10,), delta)).view_as(
                  targets["waypoints"])}
    plain = {**targets, "heading_offset": torch.zeros(targets["end_flag"].shape)}
    torch.manual_seed(1)
    a = model.training_loss(features, plain, lambda_action=1.0)
    torch.manual_seed(1)
    b = model.training_loss(features, turned, lambda_action=1.0)
    for key in ("loss_wp", "loss_cls"):
        assert key in a and torch.allclose(a[key], b[key], atol=1e-5), key
    assert not torch.allclose(a["loss_heading"], b["loss_heading"])


def test_inference_turns_every_mode_by_the_clamped_correction():
    model = tiny_model(ON)
    model.eval()
    head = model.heading_head
    with torch.no_grad():  # a head that reads δ̂ = 30° everywhere: the correction is clamped to 15°
        head.mlp[2].weight.zero_()
        head.mlp[2].bias.fill_(math.radians(30.0) / head.scale)
    features, _ = random_batch(model)
    out = model.predict(features, generator=torch.Generator().manual_seed(0))
    valid = features["frame_mask"]
    assert torch.allclose(out["heading_correction"][valid], torch.tensor(math.radians(15.0)))
    model.heading_head = None  # the same model without the turn
    bare = model.predict(features, generator=torch.Generator().manual_seed(0))
    delta = torch.full((int(valid.sum()),), math.radians(15.0))
    assert torch.allclose(out["trajectory"][valid], turn_points(bare["trajectory"][valid], delta), atol=1e-5)
    assert torch.allclose(out["modes"][valid], turn_points(bare["modes"][valid], delta), atol=1e-5)
    model.heading_head = head
    last = model.predict(features, generator=torch.Generator().manual_seed(0), last_frame_only=True)
    assert last["heading_correction"].shape == (2, 1)


def test_the_switch_needs_rotated_windows():
    cfg = compose(["experiment=tiny", *ON, "data.features.augment.yaw.probability=0.0"])
    with pytest.raises(ConfigError, match="augment.yaw.probability"):
        check_heading_head(cfg)
    OmegaConf.update(cfg, "data.features.augment.yaw.probability", 0.5)
    check_heading_head(cfg)
    default = compose(["experiment=tiny"])  # the embedded default: on, with half the windows rotated
    assert default.model.heading_head.enabled and default.data.features.augment.yaw.probability == 0.5
    check_heading_head(default)


def test_the_standardiser_uses_the_statistics_of_every_training_row_not_the_batch():
    """Rows seen in two batches are standardised by the mean and variance of all of them, in training as in eval."""
    from lad_drive.models.heading_head import RunningStandardiser

    g = torch.Generator().manual_seed(0)
    rows = torch.randn(12, 3, generator=g) * torch.tensor([1.0, 5.0, 0.1]) + torch.tensor([2.0, -1.0, 7.0])
    norm = RunningStandardiser(3, eps=0.0).train()
    norm(rows[:4])
    out = norm(rows[4:])
    assert torch.allclose(norm.mean, rows.mean(0), atol=1e-5)
    assert torch.allclose(norm.var, rows.var(0, unbiased=False), atol=1e-4)
    expected = (rows[4:] - rows.mean(0)) / rows.std(0, unbiased=False)
    assert torch.allclose(out, expected, atol=1e-4)
    assert torch.allclose(norm.eval()(rows[4:]), expected, atol=1e-4) and float(norm.count) == 12

