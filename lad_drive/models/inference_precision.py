"""Inference-time precision and weight layout of the heads, for deployment (the closed-loop agent, the latency
benchmark); training never uses it.

The heads do two kinds of work (``lad_drive/models/diffusion_decoder.py``): *per-frame* matrix-vector products —
the action decoder, LMDrive's regression heads, the diffusion decoder's conditioning — which are memory-bound, and
the diffusion decoder's *per-mode* GEMMs (K anchors per frame), which are compute-bound. So they get separate dtypes
(``agent.inference.head_dtype`` / ``decoder_dtype``). ``pack_weights`` keeps each Linear's weight also in oneDNN's
blocked layout on CPU, so no call reorders it again; without it a bf16 weight is reordered at every call, which
made bf16 matrix-vector products no faster than fp32 (``benchmarks/decoder_latency.py`` times every combination).
"""

from __future__ import annotations

import functools

import torch
from torch import nn

from lad_drive.errors import ConfigError

DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16}


@functools.cache
def packing_available() -> bool:
    """True where torch was built with oneDNN and exposes its packed-linear ops (CPU builds on x86 and ARM)."""
    if not torch.backends.mkldnn.is_available():
        return False
    return all(hasattr(torch.ops.mkldnn, op) for op in ("_reorder_linear_weight", "_linear_pointwise"))


@functools.cache
def packing_supports(dtype: torch.dtype) -> bool:
    """Whether this CPU can pack a ``dtype`` weight: oneDNN's bf16 reorder needs AVX-512 (BW/VL/DQ) or
    AVX-NE-CONVERT and raises on e.g. an AVX2-only CPU, where packed bf16 layers then take ``nn.Linear``'s path."""
    if not packing_available():
        return False
    try:
        torch.ops.mkldnn._reorder_linear_weight(torch.zeros(16, 16, dtype=dtype), None)
    except RuntimeError:
        return False
    return True


def resolve_dtype(name: str, key: str) -> torch.dtype:
    """Config string → dtype, with an error naming the config key."""
    if name not in DTYPES:
        raise ConfigError(f"{key} must be one of {sorted(DTYPES)}, got {name!r}")
    return DTYPES[name]


class PackedLinear(nn.Linear):
    """An ``nn.Linear`` (same parameters, same state-dict keys) that, when no gradient is needed, multiplies with a
    copy of its weight in oneDNN's blocked layout. The copy is rebuilt whenever the weight changes (new dtype,
    device or storage, or an in-place update), so loading new weights after packing is safe. Training, autograd,
    autocast and non-CPU tensors take ``nn.Linear``'s path."""

    @classmethod
    def wrapping(cls, linear: nn.Linear) -> PackedLinear:
        with torch.device("meta"):
            packed = cls(linear.in_features, linear.out_features, bias=linear.bias is not None)
        packed.weight, packed.bias = linear.weight, linear.bias
        packed.train(linear.training)
        return packed

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._packed: torch.Tensor | None = None
        self._packed_key: tuple | None = None

    def _usable(self, x: torch.Tensor) -> bool:
        w = self.weight
        return (x.device.type == "cpu" and w.device.type == "cpu" and x.dtype == w.dtype
                and w.dtype in (torch.float32, torch.bfloat16) and packing_supports(w.dtype)
                and not (torch.is_grad_enabled() and (w.requires_grad or x.requires_grad))
                and not torch.is_autocast_enabled("cpu"))

    def _packed_weight(self) -> torch.Tensor:
        w = self.weight
        key = (w.data_ptr(), w._version, w.dtype)
        if self._packed_key != key:
            self._packed = torch.ops.mkldnn._reorder_linear_weight(w.detach(), None)
            self._packed_key = key
        return self._packed

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self._usable(x):
            return torch.ops.mkldnn._linear_pointwise(x, self._packed_weight(), self.bias, "none", [], "")
        return super().forward(x)

    def __getstate__(self):  # copies and pickles carry the weights, not the packed layout
        state = super().__getstate__().copy()
        state["_packed"], state["_packed_key"] = None, None
        return state


def pack_linears(module: nn.Module) -> int:
    """Replace every plain ``nn.Linear`` under ``module`` by a :class:`PackedLinear` sharing its parameters;
    returns how many. Attention projections are left alone (``nn.MultiheadAttention`` reads their weights
    directly). A no-op returning 0 where oneDNN is unavailable."""
    if not packing_available():
        return 0
    count = 0
    for parent in list(module.modules()):
        for name, child in list(parent.named_children()):
            if type(child) is nn.Linear:
                setattr(parent, name, PackedLinear.wrapping(child))
                count += 1
    return count


def _head_parts(model: nn.Module) -> list[nn.Module]:
    names = ("action_decoder", "regression_heads", "diffusion_decoder")
    parts = [getattr(model, name) for name in names if getattr(model, name, None) is not None]
    return parts or [model]  # a bare head module (e.g. the benchmark's RegressionHeads)


def apply_inference_precision(model: nn.Module, head_dtype: torch.dtype = torch.float32,
                              decoder_dtype: torch.dtype = torch.float32, pack: bool = False) -> int:
    """Cast a model's heads for inference (per-frame work in ``head_dtype``, the diffusion decoder's per-mode
    modules in ``decoder_dtype``) and optionally pack Linear weights; returns the number packed. The backbone
    (encoder, Q-Former, LLM) is not touched. Every head casts its inputs to its weights' dtype and the model returns
    float32 trajectories and probabilities.

    Packing covers the per-mode GEMMs always, the per-frame matrix-vector products only in bf16: in fp32 MKL's
    unpacked sgemv was faster than oneDNN's packed path on the development CPU (measured, 4096² and 512²)."""
    packed = 0
    for part in _head_parts(model):
        part.to(head_dtype)
        per_mode = getattr(part, "per_mode_modules", lambda: [])()
        for module in per_mode:
            module.to(decoder_dtype)
        if pack:
            packed += sum(pack_linears(module) for module in per_mode)
            if head_dtype == torch.bfloat16:
                packed += pack_linears(part)
    return packed
