"""Road ahead (``model.road_head``, lad_drive/models/road_head.py; not in the paper).

Contracts: the head reads the planned route's centreline ahead (``route_ahead``, the shards' ROUTE_AHEAD_M points)
from the frame's vision tokens and learns it from the targets (NaN points carry no loss); its prediction, without
gradient, joins the ego status in the decoder's state vector c, so the decoder's input grows by 2·P; with the
heading head the road is learnt in the frame the decoder draws in (the expert's pose: a rotated window's route
turned back); off by default, and refused where no diffusion decoder reads an ego status."""

from __future__ import annotations

import math

import pytest
import torch
from test_model_support import one_torch_thread, random_batch, tiny_model  # noqa: F401

from lad_drive.constants import ROUTE_AHEAD_M
from lad_drive.errors import ConfigError
from lad_drive.models.heading_head import turn_points

ON = ["model.road_head.enabled=true"]


def _route(targets: dict, shift_y: float = 0.0) -> torch.Tensor:
    frames = targets["end_flag"].shape
    arc = torch.tensor(ROUTE_AHEAD_M)
    route = torch.stack([arc, torch.full_like(arc, shift_y)], dim=-1)
    return route.expand(*frames, -1, -1).clone()


def test_off_by_default_and_its_loss_trains_only_the_head():
    assert tiny_model().road_head is None
    model = tiny_model(ON)
    features, targets = random_batch(model)
    targets["route_ahead"] = _route(targets, shift_y=2.0)
    losses = model.training_loss(features, targets, lambda_action=1.0)
    assert losses["loss_road"] > 0 and torch.isfinite(losses["loss"])
    losses["loss_road"].backward()
    assert model.road_head.mlp[0].weight.grad.abs().sum() > 0
    model.zero_grad()
    losses = model.training_loss(features, targets, lambda_action=1.0)
    (losses["loss"] - losses["loss_road"]).backward()  # the decoder reads the road without gradient
    grad = model.road_head.mlp[0].weight.grad
    assert grad is None or grad.abs().sum() == 0
    del targets["route_ahead"]
    with pytest.raises(ValueError, match="route_ahead"):
        model.training_loss(features, targets, lambda_action=1.0)


def test_unknown_points_carry_no_loss():
    model = tiny_model(ON)
    features, targets = random_batch(model)
    targets["route_ahead"] = torch.full_like(_route(targets), float("nan"))
    losses = model.training_loss(features, targets, lambda_action=1.0)
    assert float(losses["loss_road"].detach()) == 0.0 and torch.isfinite(losses["loss"])


def test_the_decoder_reads_the_predicted_road_in_its_ego_status():
    plain, model = tiny_model(), tiny_model(ON)
    width = plain.diffusion_decoder.state_intent.net[0].in_features
    assert model.diffusion_decoder.state_intent.net[0].in_features == width + 2 * len(ROUTE_AHEAD_M)
    model.eval()
    features, _ = random_batch(model)
    with torch.no_grad():  # a head that reads "the road bends 3 m left at 20 m" everywhere
        model.road_head.mlp[2].weight.zero_()
        model.road_head.mlp[2].bias.copy_((_route({"end_flag": torch.zeros(1)}, 3.0)[0] / model.road_head.scale)
                                          .flatten())
        _, _, ego = model.rows(features)
    assert ego.shape[1] == features["ego_status"].shape[-1] + 2 * len(ROUTE_AHEAD_M)
    assert torch.allclose(ego[:, -1], torch.tensor(0.3)) and torch.allclose(ego[:, -2], torch.tensor(2.0))


def test_with_the_heading_head_the_road_is_learnt_in_the_expert_pose():
    """The same frames, once plain and once with the targets seen from a car turned by 8°: the road losses are equal."""
    model = tiny_model(ON + ["model.heading_head.enabled=true"])
    features, targets = random_batch(model)
    frames = targets["end_flag"].shape
    delta = math.radians(8.0)
    route = _route(targets, shift_y=1.0)
    plain = {**targets, "route_ahead": route, "heading_offset": torch.zeros(frames)}
    turned = {**targets, "heading_offset": torch.full(frames, delta),
              "waypoints": turn_points(targets["waypoints"].flatten(0, 1), torch.full((frames.numel(),), delta))
              .view_as(targets["waypoints"]),
              "route_ahead": turn_points(route.flatten(0, 1), torch.full((frames.numel(),), delta)).view_as(route)}
    torch.manual_seed(1)
    a = model.training_loss(features, plain, lambda_action=1.0)
    torch.manual_seed(1)
    b = model.training_loss(features, turned, lambda_action=1.0)
    assert torch.allclose(a["loss_road"], b["loss_road"], atol=1e-5)


def test_refused_without_a_decoder_that_reads_the_ego_status():
    with pytest.raises(ConfigError, match="road_head"):
        tiny_model(ON + ["model.kind=regression"])
    with pytest.raises(ConfigError, match="road_head"):
        tiny_model(ON + ["model.diffusion.state_intent.use_ego=false"])
