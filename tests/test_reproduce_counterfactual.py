"""Counterfactual intent: forcing p̂ to a one-hot action changes the trajectory only when the decoder uses p̂."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from lad_drive.config import CONF_DIR
from lad_drive.reproduce.counterfactual import endpoint_spread, forced_lateral_action
from lad_drive.reproduce.figures import plot_calibration_grid, plot_counterfactual_panel, plot_mode_outcomes


def _model(use_lateral: bool):
    from lad_drive.models import build_model

    cfg = OmegaConf.load(CONF_DIR / "model" / "tiny.yaml")
    cfg.diffusion.state_intent.use_lateral = use_lateral
    torch.manual_seed(0)
    return build_model(cfg).eval()  # no dropout: identical inputs must decode identically


def _decode(model, rows: int = 3):
    """Heads on random LLM readouts (everything after the LLM), the same noise for every call."""
    gen = torch.Generator().manual_seed(1)
    hidden = model.action_decoder.lateral[0].in_features
    readout = torch.randn(rows, hidden, generator=gen)
    ego = torch.randn(rows, 3, generator=gen)
    with torch.no_grad():
        return model.heads_from_rows(readout, readout[:, None], ego, torch.Generator().manual_seed(2))


@pytest.mark.parametrize("use_lateral", [True, False])
def test_forcing_each_action_follows_intent_only_when_conditioned(use_lateral):
    model = _model(use_lateral)
    trajectories = {}
    for action in range(6):
        with forced_lateral_action(model, action):
            out = _decode(model)
        assert torch.equal(out["action_probs"][0], torch.nn.functional.one_hot(torch.tensor(action), 6).float())
        trajectories[action] = out["trajectory"][0].numpy()
    spread = endpoint_spread(trajectories)
    assert spread > 0.0 if use_lateral else spread == pytest.approx(0.0, abs=1e-5)
    # The hook is gone after the block: p̂ is the model's own again.
    assert not torch.equal(_decode(model)["action_probs"][0], torch.eye(6)[5])


def test_forced_action_must_be_a_lateral_action():
    with pytest.raises(ValueError, match="0..5"):
        with forced_lateral_action(_model(True), 6):
            pass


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
