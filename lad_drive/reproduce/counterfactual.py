"""Counterfactual intent: decode the same scene with p̂ replaced by each one-hot lateral action.

``model.predict(..., lateral_probs=one_hot)`` feeds the forced distribution to the diffusion decoder's
state-intent input (rows conditioned on the lateral action follow it; rows that are not must not move) and
reports it as ``action_probs``. Everything before the action decoder is unchanged, and every action is decoded
with the same diffusion noise, so any difference between the trajectories is the intent's doing.
"""

from __future__ import annotations

import numpy as np
import torch

from lad_drive.constants import NUM_LATERAL_ACTIONS


def one_hot_intent(action: int) -> torch.Tensor:
    """p̂ = one-hot of ``action`` (0..5, the index order of lad_drive.constants.LATERAL_ACTIONS)."""
    if not 0 <= int(action) < NUM_LATERAL_ACTIONS:
        raise ValueError(f"lateral action must be in 0..{NUM_LATERAL_ACTIONS - 1}, got {action}")
    return torch.nn.functional.one_hot(torch.tensor(int(action)), NUM_LATERAL_ACTIONS).float()


@torch.no_grad()
def counterfactual_predictions(model, features: dict, actions=tuple(range(NUM_LATERAL_ACTIONS)),
                               seed: int = 0) -> dict[int, dict[str, torch.Tensor]]:
    """``{action: model.predict(features)}`` with p̂ forced to each one-hot action (same diffusion noise each time)."""
    return {int(action): model.predict(features, generator=torch.Generator().manual_seed(seed),
                                       lateral_probs=one_hot_intent(action))
            for action in actions}


def endpoint_spread(trajectories: dict[int, np.ndarray]) -> float:
    """Largest distance between the 2.5 s endpoints of the per-action trajectories [5,2]: 0 = intent ignored."""
    ends = np.stack([np.asarray(t, dtype=np.float64)[-1] for t in trajectories.values()])
    return float(np.max(np.linalg.norm(ends[:, None] - ends[None], axis=-1))) if len(ends) > 1 else 0.0
