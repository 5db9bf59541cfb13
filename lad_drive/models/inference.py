"""The deployment path of a trained model: what the closed-loop agent and the latency benchmarks run, never training.

``lad_drive/models/`` holds the paper's modules written plainly, in one dtype. :func:`prepare_for_inference`
transforms a trained model in place, keeping its parameters and state-dict keys, into one that computes the same
faster on a CPU (``tests/test_model_inference.py`` proves "the same"):

* **Conditioning once per frame.** Sampling calls the decoder at two denoising steps on the same frame; the
  bottleneck h′, z_si and the attention over them do not depend on the step, so they are computed once.
* **The single-key shortcut.** With one key/value token (the paper's h′, and z_si) the attention weight is 1, so
  MHCA(q, kv, kv) = out_proj(v_proj(kv)) for every query: one vector per frame instead of K attention calls.
* **Only the confidences read.** Sampling keeps the final step's last-layer scores; no other confidence head runs.
* **Per-work dtypes and packed weights.** The heads do two kinds of work: *per-frame* matrix-vector products (the
  action decoder, LMDrive's regression heads, the decoder's conditioning), memory-bound, and the decoder's
  *per-mode* GEMMs (K anchors per frame: anchor encoder, norms, FFN, offset and confidence heads), compute-bound. So
  they get separate dtypes (``agent.inference.head_dtype`` / ``decoder_dtype``); every module then casts its inputs
  to its own dtype (a forward pre-hook), and the model still returns float32. ``pack`` keeps each Linear's weight
  also in oneDNN's blocked layout on CPU, so no call reorders it again; without it a bf16 weight is reordered at
  every call, which made bf16 matrix-vector products no faster than fp32 (``benchmarks/decoder_latency.py`` times
  every combination).
"""

from __future__ import annotations

import functools

import torch
import torch.nn.functional as F
from torch import nn

from lad_drive.errors import ConfigError
from lad_drive.models.diffusion_decoder import DiffusionDecoder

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


def per_mode_modules(decoder: DiffusionDecoder) -> list[nn.Module]:
    """The decoder's modules that run on every one of the K modes (the rest run once per frame or step)."""
    modules: list[nn.Module] = [decoder.anchor_encoder]
    for layer in decoder.layers:
        norms = [layer.norm1, layer.norm3] + ([layer.norm2] if layer.state_intent_attention is not None else [])
        modules += [*norms, layer.ffn, layer.confidence_head, layer.offset_head]
    return modules


def prepare_for_inference(model: nn.Module, head_dtype: torch.dtype = torch.float32,
                          decoder_dtype: torch.dtype = torch.float32, pack: bool = False) -> int:
    """Turn a trained model (or a bare head module) into its deployment form, in place: the diffusion decoder
    becomes a :class:`FastDiffusionDecoder`; the heads' per-frame work runs in ``head_dtype``, the decoder's per-mode
    modules in ``decoder_dtype``; optionally Linear weights are packed. Returns the number of packed Linears. The
    backbone (encoder, Q-Former, LLM) and the heading and drivable heads are not touched.

    Packing covers the per-mode GEMMs always, the per-frame matrix-vector products only in bf16: in fp32 MKL's
    unpacked sgemv was faster than oneDNN's packed path on the development CPU (measured, 4096² and 512²)."""
    packed = 0
    parts = _head_parts(model)
    for part in parts:
        part.to(head_dtype)
        per_mode = per_mode_modules(part) if isinstance(part, DiffusionDecoder) else []
        for module in per_mode:
            module.to(decoder_dtype)
        if pack:
            packed += sum(pack_linears(module) for module in per_mode)
            if head_dtype == torch.bfloat16:
                packed += pack_linears(part)
        if per_mode:  # the diffusion decoder
            schedule = getattr(model, "schedule", None)
            FastDiffusionDecoder.converting(part, None if schedule is None else schedule.inference_timesteps()[-1][0])
    if head_dtype != torch.float32 or decoder_dtype != torch.float32:
        for part in parts:  # mixed or bf16 work: every module casts its inputs to its own dtype
            for module in part.modules():
                if next(module.parameters(recurse=False), None) is not None:
                    module.register_forward_pre_hook(_cast_inputs_to_own_dtype, with_kwargs=True)
    return packed


def _cast_inputs_to_own_dtype(module: nn.Module, args: tuple, kwargs: dict) -> tuple[tuple, dict]:
    dtype = next(module.parameters(recurse=False)).dtype

    def cast(x):
        return x.to(dtype) if isinstance(x, torch.Tensor) and x.is_floating_point() else x

    return tuple(cast(a) for a in args), {k: cast(v) for k, v in kwargs.items()}


def single_key_value(attention: nn.MultiheadAttention, kv: torch.Tensor) -> torch.Tensor | None:
    """MHCA(query, kv, kv) when ``kv`` holds one key, at inference: the softmax weight is 1, so the result is
    out_proj(v_proj(kv)) for every query (the q/k projections cannot matter) — one [N, 1, d] vector per row,
    independent of the queries and of the denoising step. ``None`` where that shortcut does not apply."""
    if kv.shape[1] != 1 or attention.training:
        return None
    d, weight = attention.embed_dim, attention.in_proj_weight
    return attention.out_proj(F.linear(kv.to(weight.dtype), weight[2 * d :], attention.in_proj_bias[2 * d :]))


def cross_attend(attention: nn.MultiheadAttention, query: torch.Tensor, kv: torch.Tensor,
                 value: torch.Tensor | None = None) -> torch.Tensor:
    """MHCA(query, kv, kv) in the query's dtype; ``value`` is :func:`single_key_value`'s result (``None``: run the
    attention)."""
    if value is not None:
        return value.to(query.dtype).expand(-1, query.shape[1], -1)
    dtype = attention.in_proj_weight.dtype
    kv = kv.to(dtype)
    return attention(query.to(dtype), kv, kv, need_weights=False)[0].to(query.dtype)


class FastDiffusionDecoder(DiffusionDecoder):
    """The deployment twin of :class:`DiffusionDecoder`: the same parameters and the same results, with the
    per-frame conditioning computed once per frame (reused while the caller passes the same ``context`` and
    ``state_intent`` tensors, as sampling does at every denoising step), the single-key shortcut, and the confidence
    head run only where sampling reads it (the last layer at ``final_timestep``; ``None`` logits elsewhere).
    Training (or any call with gradients) takes the plain decoder's path."""

    final_timestep: int | None
    _frame: tuple | None

    @classmethod
    def converting(cls, decoder: DiffusionDecoder, final_timestep: int | None) -> FastDiffusionDecoder:
        """``decoder`` itself, now of this class (its modules, parameters and hooks unchanged)."""
        decoder.__class__ = cls
        decoder.final_timestep = final_timestep
        decoder._frame = None
        return decoder

    def forward(self, points: torch.Tensor, t: torch.Tensor, context: torch.Tensor,
                state_intent: torch.Tensor | None = None) -> list[tuple[torch.Tensor, torch.Tensor | None]]:
        if self.training or torch.is_grad_enabled():
            self._frame = None
            return super().forward(points, t, context, state_intent)
        h, z_si, values = self._conditioning(context, state_intent)
        t_emb = self.time_embedding(t)
        z_a = self.anchor_encoder(points)
        scored = self.final_timestep is None or t.numel() != 1 or int(t) == self.final_timestep
        outputs = []
        last = len(self.layers) - 1
        for i, (layer, (context_value, state_value)) in enumerate(zip(self.layers, values, strict=True)):
            f = layer.norm1(z_a + cross_attend(layer.context_attention, z_a, h, context_value))
            if layer.state_intent_attention is not None:
                f = layer.norm2(f + cross_attend(layer.state_intent_attention, f, z_si, state_value))
            f = layer.modulate(f, t_emb, z_si)
            refined = points + layer.offset_head(f)
            outputs.append((refined, layer.confidence_head(f) if scored and i == last else None))
            points = refined
        return outputs

    def _conditioning(self, context: torch.Tensor, state_intent: torch.Tensor | None):
        """(h′, z_si, per layer the single-key attention values or None) of this frame, computed on its first call."""
        frame = self._frame
        if frame is not None and frame[0] is context and frame[1] is state_intent:
            return frame[2]
        h, z_si = self.condition(context, state_intent)
        values = []
        for layer in self.layers:
            state = None if layer.state_intent_attention is None else single_key_value(layer.state_intent_attention,
                                                                                        z_si)
            pair = (single_key_value(layer.context_attention, h), state)
            values.append(tuple(None if v is None else v.to(layer.norm1.weight.dtype) for v in pair))
        self._frame = (context, state_intent, (h, z_si, values))
        return self._frame[2]
