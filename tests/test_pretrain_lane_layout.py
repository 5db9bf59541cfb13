"""The shards' lane layout (where the planned route's centreline lies in the ego frame) and the encoder
pretraining's heads and recipe.

Contract: ``route_ahead`` [T, 5, 2] holds the route plan (``future_waypoints``) at 0, 5, ..., 20 m along it, in
the frame's ego frame (x forward, y left); a car 1 m right of its lane centre sees the first point at y = +1. It is
NaN where the measurement has no plan (real LMDrive data without ``future_waypoints``). (Its pretraining target,
``pretrain.lane_points``, was taken out after ``f5b8d08``; ``scripts/lane_offset_probe.py`` still reads it.)
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from data_tools.samples import ROUTE_AHEAD_M, route_ahead
from lad_drive.data.frames import ego_to_gps
from lad_drive.training.pretrain_encoder import PerceptionHeads


def _plan(points_ego, origin, theta):
    return [[*map(float, p), 4] for p in ego_to_gps(np.asarray(points_ego, float), origin, theta)]


def test_route_ahead_of_a_car_right_of_a_straight_lane():
    origin, theta = np.array([10.0, -3.0]), 0.7
    # Lane centre 1 m to the car's left, running straight ahead, sampled every metre from 0.5 m behind.
    plan = _plan([[x, 1.0] for x in np.arange(-0.5, 40.0, 1.0)], origin, theta)
    lane = route_ahead({"future_waypoints": plan}, origin, theta)
    assert lane.shape == (len(ROUTE_AHEAD_M), 2)
    np.testing.assert_allclose(lane[:, 1], 1.0, atol=1e-9)
    np.testing.assert_allclose(lane[:, 0], np.array(ROUTE_AHEAD_M) - 0.5, atol=1e-9)


def test_route_ahead_follows_a_bend_and_is_nan_past_the_plan():
    origin, theta = np.array([0.0, 0.0]), 0.0
    # 10 m straight, then a quarter circle of radius 10 m to the left (arc length 15.7 m): 25.7 m of plan.
    straight = [[x, 0.0] for x in np.arange(0.0, 10.0, 0.5)]
    arc = [[10 + 10 * np.sin(a), 10 - 10 * np.cos(a)] for a in np.linspace(0, np.pi / 2, 60)]
    lane = route_ahead({"future_waypoints": _plan(straight + arc, origin, theta)}, origin, theta)
    np.testing.assert_allclose(lane[:3], [[0, 0], [5, 0], [10, 0]], atol=1e-6)
    # 20 m along = 10 m into the bend = 1 rad: (10 + 10 sin 1, 10 - 10 cos 1) = (18.41, 4.60).
    np.testing.assert_allclose(lane[4], [10 + 10 * np.sin(1.0), 10 - 10 * np.cos(1.0)], atol=0.02)
    short = route_ahead({"future_waypoints": _plan(straight, origin, theta)}, origin, theta)
    assert np.isnan(short[3:]).all() and np.isfinite(short[:2]).all(), "past a 9.5 m plan: no target"
    assert np.isnan(route_ahead({}, origin, theta)).all(), "no plan (real LMDrive data): no target"


def test_the_heading_target_adds_one_query_and_needs_rotated_clips():
    """``pretrain.heading_target``: one more query regresses the yaw augmentation's angle (δ / scale), so the frozen
    tokens carry how far the car is turned from the expert's heading; off, the heads are as before."""
    from omegaconf import OmegaConf

    from lad_drive.config import compose
    from lad_drive.errors import ConfigError
    from lad_drive.training.pretrain_encoder import pretrain_encoder

    plain = PerceptionHeads(16, 8, 2, 32, 0.02, 3)
    turned = PerceptionHeads(16, 8, 2, 32, 0.02, 3, heading=True)
    assert turned.num_queries == plain.num_queries + 1 and "heading" not in plain(torch.zeros(2, 7, 16))
    out = turned(torch.zeros(2, 7, 16))
    assert out["heading"].shape == (2,) and out["light"].shape[0] == 2 and out["junction"].shape == (2, 3)
    cfg = compose(["experiment=tiny", "pretrain.heading_target=true", "data.features.augment.yaw.probability=0.0"])
    with pytest.raises(ConfigError, match="augment.yaw.probability"):
        pretrain_encoder(cfg)
    assert OmegaConf.select(cfg, "pretrain.loss_weights.heading") == 1.0
    assert compose(["experiment=tiny"]).pretrain.heading_target, "the embedded default pretrains the heading target"


def test_the_pretraining_recipe_names_what_the_encoder_weights_depend_on(tmp_path):
    """The pipeline's pretraining stage is up to date only for the recipe it was pretrained with (part of its
    fingerprint, and saved with the encoder): the pretraining config, the encoder architecture and the
    augmentation count; its output path and how later stages use the encoder (frozen or not) do not."""
    from omegaconf import OmegaConf

    from lad_drive.config import compose
    from lad_drive.training.pretrain_encoder import pretrain_recipe

    cfg = compose(["experiment=tiny"])
    recipe = pretrain_recipe(cfg)
    same = compose(["experiment=tiny", f"pretrain.output={tmp_path}/elsewhere.pt", "model.vision_encoder.frozen=false"])
    assert pretrain_recipe(same) == recipe
    flipped = f"pretrain.heading_target={str(not cfg.pretrain.heading_target).lower()}"
    for change in ("pretrain.epochs=7", "data.features.augment.yaw.probability=0.25", flipped):
        assert pretrain_recipe(compose(["experiment=tiny", change])) != recipe, change
    assert OmegaConf.select(cfg, "pretrain.output") not in str(recipe)
