"""Counterfactual intent: forcing p̂ to a one-hot action changes the trajectory only when the decoder uses p̂."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_model_support import tiny_cfg

from lad_drive.reproduce.counterfactual import endpoint_spread, one_hot_intent
from lad_drive.reproduce.figures import plot_calibration_grid, plot_counterfactual_panel, plot_mode_outcomes


def _model(use_lateral: bool):
    from lad_drive.models import build_model

    cfg = tiny_cfg()
    cfg.diffusion.state_intent.use_lateral = use_lateral
    torch.manual_seed(0)
    return build_model(cfg).eval()  # no dropout: identical inputs must decode identically


def _decode(model, lateral_probs=None, rows: int = 3):
    """Heads on random LLM readouts (everything after the LLM), the same noise for every call."""
    gen = torch.Generator().manual_seed(1)
    hidden = model.action_decoder.lateral[0].in_features
    readout = torch.randn(rows, hidden, generator=gen)
    ego = torch.randn(rows, 3, generator=gen)
    with torch.no_grad():
        return model.heads_from_rows(readout, readout[:, None], ego, torch.Generator().manual_seed(2), lateral_probs)


@pytest.mark.parametrize("use_lateral", [True, False])
def test_forcing_each_action_follows_intent_only_when_conditioned(use_lateral):
    model = _model(use_lateral)
    trajectories = {}
    for action in range(6):
        out = _decode(model, one_hot_intent(action))
        assert torch.equal(out["action_probs"], torch.eye(6)[action].expand(3, 6))  # every row, reported as p̂
        trajectories[action] = out["trajectory"][0].numpy()
    spread = endpoint_spread(trajectories)
    assert spread > 0.0 if use_lateral else spread == pytest.approx(0.0, abs=1e-5)
    # Without the argument p̂ is the model's own again, and forcing the model's own p̂ changes nothing.
    own = _decode(model)
    assert not torch.equal(own["action_probs"][0], torch.eye(6)[5])
    torch.testing.assert_close(_decode(model, own["action_probs"][0])["trajectory"][0], own["trajectory"][0])


def test_forced_intent_must_be_one_distribution_over_the_six_actions():
    with pytest.raises(ValueError, match="0..5"):
        one_hot_intent(6)
    with pytest.raises(ValueError, match="shape"):
        _decode(_model(True), torch.ones(3, 6) / 6)


def test_study_figures_draw_from_synthetic_inputs():
    traj = {a: np.linspace([2, a - 2.5], [10, 3 * (a - 2.5)], 5) for a in range(6)}
    fig = plot_counterfactual_panel(traj, np.full(6, 1 / 6), traj[2], "turn left at the next intersection")
    assert len(fig.axes[0].lines) == 6 + 1 + 1  # six actions, expert, ego marker
    outcomes = {"regression": {"instructed": 0.4, "other_mode": 0.1, "averaged": 0.5, "off_mode": 0.0},
                "diffusion": {"instructed": 0.8, "other_mode": 0.1, "averaged": 0.05, "off_mode": 0.05}}
    assert len(plot_mode_outcomes(outcomes).axes[0].patches) == 2 * 4
    bins = {"bin_edges": np.linspace(0, 1, 11).tolist(), "count": [0] * 9 + [4],
            "confidence": [float("nan")] * 9 + [0.95], "accuracy": [float("nan")] * 9 + [0.75]}
    assert len(plot_calibration_grid({"a": (bins, 0.2), "b": (bins, 0.1)}).axes) == 3
