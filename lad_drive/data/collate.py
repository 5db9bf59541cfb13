"""Batch variable-length clips: pad every tensor along its first dim (frames or tokens) to the longest one.

Padding values are chosen so padded entries are ignored downstream: masks pad with False, action labels with −1
(the losses' ignore index), instruction ids with the tokenizer's pad id, everything else with 0.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torch.nn.utils.rnn import pad_sequence

# Keys whose padding must not look like a valid label.
IGNORE_LABEL_KEYS = ("lateral_action", "longitudinal_action", "light_state")
IGNORE_LABEL = -1


def _pad_value(key: str, pad_token_id: int) -> float | int | bool:
    if key == "instruction_ids":
        return pad_token_id
    if key in IGNORE_LABEL_KEYS:
        return IGNORE_LABEL
    return 0


def collate_features(items: Sequence[Mapping[str, torch.Tensor]], pad_token_id: int = 0) -> dict[str, torch.Tensor]:
    """Batch feature (or target) dicts that share their keys."""
    if not items:
        raise ValueError("collate_features: empty batch")
    keys = list(items[0].keys())
    for item in items[1:]:
        if list(item.keys()) != keys:
            raise ValueError(f"collate_features: samples have different keys: {keys} vs {list(item.keys())}")
    return {k: pad_sequence([item[k] for item in items], batch_first=True, padding_value=_pad_value(k, pad_token_id))
            for k in keys}


def collate_clips(samples: Sequence[Mapping[str, Any]], pad_token_id: int = 0) -> dict[str, Any]:
    """``[{"key", "instruction", "features", "targets"}, ...]`` -> ``{"keys", "instructions", "features", "targets"}``."""
    samples = list(samples)
    return {
        "keys": [str(s.get("key", "")) for s in samples],
        "instructions": [str(s.get("instruction", "")) for s in samples],
        "features": collate_features([s["features"] for s in samples], pad_token_id),
        "targets": collate_features([s["targets"] for s in samples], pad_token_id),
    }


class ClipCollator:
    """Picklable ``collate_fn`` carrying the pad id (DataLoader workers need a top-level callable)."""

    def __init__(self, pad_token_id: int = 0):
        self.pad_token_id = int(pad_token_id)

    def __call__(self, samples: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
        return collate_clips(samples, self.pad_token_id)
