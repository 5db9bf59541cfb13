"""Counterfactual intent: decode the same scene with p̂ replaced by each one-hot lateral action.

The model has no action-override argument yet, so the override is a forward hook on ``model.action_decoder``
that swaps its ``lateral_logits`` for the logits of a one-hot distribution (0 for the chosen action, a large
negative value elsewhere): ``predict`` then reports p̂ = one-hot and, for rows whose decoder is conditioned on
the lateral action, the diffusion decoder sees that intent. Everything before the action decoder is unchanged.
"""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np
import torch

from lad_drive.constants import LATERAL_ACTIONS, NUM_LATERAL_ACTIONS

# Logit of the non-chosen actions: softmax turns it into exactly 0 in float32 without producing NaN.
SUPPRESSED_LOGIT = -1.0e4


@contextmanager
def forced_lateral_action(model, action: int):
    """Within the block, ``model``'s action decoder outputs the one-hot p̂ of ``action`` (0..5)."""
    if not 0 <= int(action) < NUM_LATERAL_ACTIONS:
        raise ValueError(f"lateral action must be in 0..{NUM_LATERAL_ACTIONS - 1}, got {action}")

    def hook(_module, _inputs, output):
        logits = output["lateral_logits"]
        forced = torch.full_like(logits, SUPPRESSED_LOGIT)
        forced[..., int(action)] = 0.0
        return {**output, "lateral_logits": forced}

    handle = model.action_decoder.register_forward_hook(hook)
    try:
        yield
    finally:
        handle.remove()


@torch.no_grad()
def counterfactual_predictions(model, features: dict, actions=tuple(range(NUM_LATERAL_ACTIONS)),
                               seed: int = 0) -> dict[int, dict[str, torch.Tensor]]:
    """``{action: model.predict(features)}`` with p̂ forced to each one-hot action (same diffusion noise each time)."""
    out = {}
    for action in actions:
        with forced_lateral_action(model, action):
            out[int(action)] = model.predict(features, generator=torch.Generator().manual_seed(seed))
    return out


def endpoint_spread(trajectories: dict[int, np.ndarray]) -> float:
    """Largest distance between the 2.5 s endpoints of the per-action trajectories [5,2]: 0 = intent ignored."""
    ends = np.stack([np.asarray(t, dtype=np.float64)[-1] for t in trajectories.values()])
    return float(np.max(np.linalg.norm(ends[:, None] - ends[None], axis=-1))) if len(ends) > 1 else 0.0


def action_names(actions) -> list[str]:
    return [LATERAL_ACTIONS[int(a)] for a in actions]
