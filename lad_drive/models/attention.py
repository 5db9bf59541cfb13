"""``sdpa_float32``: transformers' scaled-dot-product attention computed in float32 under autocast.

Under CPU bf16 autocast, SDPA runs in bf16, and its backward is several times slower than in float32 at the
embedded default's shapes (a few heads of 32 dimensions over ≤ 70 tokens, docs/results.md §22): the attention
itself is a small share of the FLOPs, but not of the time. This implementation casts query, key, value and a
floating mask to float32 and runs transformers' own ``sdpa`` with autocast off, then returns the output in the
query's dtype, so the projections around it keep bf16. It is the exact computation bf16 approximates; pick it per
module with ``attn_implementation: sdpa_float32`` (``model.llm`` and ``model.qformer``)."""

from __future__ import annotations

import torch
from transformers import AttentionInterface, AttentionMaskInterface
from transformers.integrations.sdpa_attention import sdpa_attention_forward
from transformers.masking_utils import sdpa_mask

FLOAT32_SDPA = "sdpa_float32"


def _float32(tensor: torch.Tensor | None) -> torch.Tensor | None:
    return tensor.float() if tensor is not None and tensor.is_floating_point() else tensor


def sdpa_float32_attention_forward(module: torch.nn.Module, query: torch.Tensor, key: torch.Tensor,
                                   value: torch.Tensor, attention_mask: torch.Tensor | None, **kwargs):
    """transformers' ``sdpa`` attention on float32 inputs, autocast off; the output in ``query``'s dtype."""
    with torch.autocast(query.device.type, enabled=False):
        output, weights = sdpa_attention_forward(module, query.float(), _float32(key), _float32(value),
                                                 _float32(attention_mask), **kwargs)
    return output.to(query.dtype), weights


AttentionInterface.register(FLOAT32_SDPA, sdpa_float32_attention_forward)
AttentionMaskInterface.register(FLOAT32_SDPA, sdpa_mask)  # the same masks as ``sdpa``
