"""``agent.inference.target_margin_m``: the agent drives the most confident of the modes that head for the route's
target point — a mode whose path passes more than the margin farther from the point than the closest mode's is out;
among the rest the model's score decides; off (null), the most confident mode drives, as in the paper."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_agent_driving import RUN_CFG, _agent_cfg, _observation
from test_model_support import tiny_cfg

from lad_drive.agent.loading import build_agent
from lad_drive.agent.mode_selection import path_distances, toward_point
from lad_drive.errors import ConfigError
from lad_drive.models import build_model

STRAIGHT = np.array([[2.0, 0.0], [4.0, 0.0], [6.0, 0.0], [8.0, 0.0], [10.0, 0.0]])
LEFT = np.array([[2.0, 0.5], [4.0, 2.0], [5.0, 4.0], [5.5, 6.0], [5.5, 8.0]])  # ego frame: y left
MODES = np.stack([STRAIGHT, LEFT])


def test_the_distance_is_the_closest_approach_of_the_path_from_the_car():
    # (5, 3): the straight path passes at (5, 0); the left turn's segment (4, 2)-(5, 4) at (4.6, 3.2)
    assert np.allclose(path_distances(MODES, np.array([5.0, 3.0])), [3.0, np.sqrt(0.2)])
    # far ahead: the straight path's end (10, 0); the left turn comes closest at its bend (5, 4)
    assert np.allclose(path_distances(MODES, np.array([20.0, 0.0])), [10.0, np.sqrt(241.0)])
    # behind the car: both paths start at the car itself
    assert np.allclose(path_distances(MODES, np.array([-3.0, 4.0])), [5.0, 5.0])


def test_a_confident_mode_that_heads_away_from_the_target_is_not_driven():
    scores = np.array([0.9, 0.1])  # the model prefers straight on
    target_left = np.array([5.0, 12.0])  # the route goes left: the turn passes 4 m away, straight on 11.2 m
    assert toward_point(MODES, scores, target_left, margin_m=2.0) == 1
    assert toward_point(MODES, scores, target_left, margin_m=10.0) == 0  # a wide margin keeps both: the score decides
    target_ahead = np.array([25.0, 0.0])
    assert toward_point(MODES, scores, target_ahead, margin_m=2.0) == 0


def test_among_the_modes_near_the_target_the_score_decides():
    wide_left = LEFT + np.array([0.0, 0.5])
    modes = np.stack([STRAIGHT, LEFT, wide_left])
    scores = np.array([0.5, 0.2, 0.3])
    assert toward_point(modes, scores, np.array([5.0, 12.0]), margin_m=2.0) == 2  # both turns are near: 0.3 > 0.2


@pytest.fixture(scope="module")
def tiny_model():
    torch.manual_seed(0)
    return build_model(tiny_cfg())


@pytest.mark.parametrize("margin", [None, 2.0])
def test_the_agent_drives_the_selected_mode(margin, tiny_model):
    """In the agent: off, the model's own (most confident) trajectory drives; on, the mode toward_point picks for
    the tick's target point."""
    agent = build_agent(tiny_model, _agent_cfg(**{"controller.initial_brake_ticks": 0,
                                                  "inference.target_margin_m": "null" if margin is None else margin}),
                        RUN_CFG)
    for t in range(3):
        agent.step(_observation(t))
    info = agent.last
    assert info.modes is not None and info.target_point is not None
    if margin is None:
        assert np.array_equal(info.trajectory, info.modes[int(np.argmax(info.mode_scores))])
    else:
        chosen = toward_point(info.modes, info.mode_scores, info.target_point, margin)
        assert np.array_equal(info.trajectory, info.modes[chosen])


def test_a_negative_margin_is_a_config_error(tiny_model):
    with pytest.raises(ConfigError, match="target_margin_m"):
        build_agent(tiny_model, _agent_cfg(**{"inference.target_margin_m": -1.0}), RUN_CFG)


def test_the_embedded_default_selects_toward_the_target_in_its_closed_loop_stage_only():
    """``experiment=tiny`` sets the margin for the closed-loop stage's agent (the experiment's ``agent`` section);
    the DAgger rounds build their agent from conf/agent/default.yaml, where it stays null (the paper's argmax), so
    the expert labels the model's own choices and the trained model does not depend on the selection."""
    from lad_drive.agent.config import as_agent_config, load_agent_config
    from lad_drive.config import compose

    cfg = compose(["experiment=tiny"])
    assert as_agent_config(cfg).inference.target_margin_m == 2.0
    assert load_agent_config().inference.target_margin_m is None
    assert as_agent_config(cfg).safety_brake.enabled and not load_agent_config().safety_brake.enabled  # §37 too
    assert as_agent_config(cfg).kerb_avoidance.enabled and not load_agent_config().kerb_avoidance.enabled  # §40
