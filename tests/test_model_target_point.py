"""The route's target point as a decoder input (``model.diffusion.state_intent.use_target_point``; not in the paper).

Contracts: off (the paper's c = ego ⊕ p̂), the target point changes nothing; on, c gains two entries — the point
(ego frame, divided by ``target_point_scale_m``) — and the decoder's trajectory depends on it; with the heading
head the point is turned into the frame the trajectory heads predict in, so a rotated window (targets and point
turned together) gives the same trajectory losses as the plain one; ``target_point_dropout`` zeroes the point of a
share of training rows only, never at inference; at inference the point is turned by the head's δ̂."""

from __future__ import annotations

import math

import pytest
import torch
from test_model_support import one_torch_thread, random_batch, tiny_model  # noqa: F401

from lad_drive.errors import ConfigError
from lad_drive.models.heading_head import turn_points

ON = ["model.diffusion.state_intent.use_target_point=true"]


def _predict(model, features):
    model.eval()
    return model.predict(features, generator=torch.Generator().manual_seed(0))["trajectory"]


def test_off_by_default_the_target_point_changes_nothing():
    model = tiny_model()
    features, _ = random_batch(model)
    moved = {**features, "target_point": features["target_point"] + 10.0}
    assert torch.equal(_predict(model, features), _predict(model, moved))
    assert model.rows(features)[2].shape[-1] == 3  # ego rows = the ego status alone


def test_on_the_decoder_reads_the_scaled_point():
    model = tiny_model(ON)
    features, _ = random_batch(model)
    _, _, ego = model.rows(features)
    valid = features["frame_mask"]
    assert ego.shape[-1] == 3 + 2
    assert torch.allclose(ego[:, 3:], features["target_point"][valid] / 25.0)
    moved = {**features, "target_point": features["target_point"] + 10.0}
    assert not torch.allclose(_predict(model, features), _predict(model, moved))
    del features["target_point"]
    with pytest.raises(ValueError, match="target_point"):
        model.rows(features)


def test_a_rotated_window_turns_the_point_with_the_targets():
    """Targets and target point seen from a car turned by 8°: the decoder gets the plain window's inputs and
    targets back, so its losses are equal (only the heading head's loss differs)."""
    model = tiny_model([*ON, "model.heading_head.enabled=true"])
    features, targets = random_batch(model)
    features["target_point"] = features["target_point"] * 10.0
    delta = math.radians(8.0)
    turn = torch.full((10,), delta)
    turned_features = {**features, "target_point": turn_points(features["target_point"].flatten(0, 1), turn).view(
        2, 5, 2)}
    turned = {**targets, "heading_offset": torch.full(targets["end_flag"].shape, delta),
              "waypoints": turn_points(targets["waypoints"].flatten(0, 1), turn).view_as(targets["waypoints"])}
    plain = {**targets, "heading_offset": torch.zeros(targets["end_flag"].shape)}
    torch.manual_seed(1)
    a = model.training_loss(features, plain, lambda_action=1.0)
    torch.manual_seed(1)
    b = model.training_loss(turned_features, turned, lambda_action=1.0)
    for key in ("loss_wp", "loss_cls"):
        assert torch.allclose(a[key], b[key], atol=1e-5), key
    torch.manual_seed(1)  # the point left unturned: the decoder sees another input
    c = model.training_loss(turned_features, {**turned, "heading_offset": torch.zeros_like(turned["heading_offset"])},
                            lambda_action=1.0)
    assert not torch.allclose(a["loss_wp"], c["loss_wp"], atol=1e-5)


def test_inference_turns_the_point_by_the_heading_heads_correction():
    """At inference the point is turned by −δ̂ (the head's estimate), the frame the trajectory heads predict in;
    ``inference_rows`` is what ``predict`` and the counterfactual decodes (eval/intent.py) give the heads."""
    model = tiny_model([*ON, "model.heading_head.enabled=true"])
    model.eval()
    features, _ = random_batch(model)
    with torch.no_grad():
        _, _, ego = model.rows(features)
        inputs = model.inference_rows(features)
    assert inputs.delta is not None and inputs.delta.shape == (ego.shape[0],)
    assert torch.equal(inputs.ego[:, :3], ego[:, :3])  # the ego status itself is not turned
    assert torch.allclose(inputs.ego[:, 3:], turn_points(ego[:, 3:], -inputs.delta))
    last = model.inference_rows(features, last_frame_only=True)
    assert last.ego.shape[0] == features["frame_mask"].shape[0]  # one row per clip


def test_dropout_zeroes_points_in_training_only():
    model = tiny_model([*ON, "model.diffusion.state_intent.target_point_dropout=0.5"])
    features, targets = random_batch(model)
    eval_a = _predict(model, features)
    eval_b = _predict(model, features)
    assert torch.equal(eval_a, eval_b)  # inference keeps every point
    model.train()
    seen = []
    original = model._state_intent
    model._state_intent = lambda ego, *args: seen.append(ego.detach().clone()) or original(ego, *args)
    torch.manual_seed(3)
    model.training_loss(features, targets, lambda_action=1.0)
    rows = seen[0][:, 3:]
    zeroed = (rows == 0).all(dim=-1)
    assert 0 < int(zeroed.sum()) < rows.shape[0]  # some rows lost their point, some kept it


@pytest.mark.parametrize("override, match", [("target_point_dropout=1.0", "target_point_dropout"),
                                             ("target_point_scale_m=0", "target_point_scale_m")])
def test_bad_settings_are_named(override, match):
    with pytest.raises(ConfigError, match=match):
        tiny_model([*ON, f"model.diffusion.state_intent.{override}"])
