"""Inference precision of the heads (agent.inference.head_dtype / decoder_dtype / pack_weights): which modules get
which dtype, that packed weights compute the same Linear, and that nothing about training or checkpoints changes."""

from __future__ import annotations

import copy

import pytest
import torch
from test_model_support import one_torch_thread, random_batch, tiny_model  # noqa: F401
from torch import nn

from lad_drive.errors import ConfigError
from lad_drive.models import inference_precision
from lad_drive.models.inference_precision import (
    PackedLinear,
    apply_inference_precision,
    pack_linears,
    packing_available,
    packing_supports,
    resolve_dtype,
)

needs_onednn = pytest.mark.skipif(not packing_available(), reason="torch built without oneDNN")
F32, BF16 = torch.float32, torch.bfloat16


@needs_onednn
@pytest.mark.parametrize("dtype, tolerance", [(F32, 1e-5), (BF16, 0.0)])
def test_packed_linear_computes_the_same_linear(dtype, tolerance):
    linear = nn.Linear(64, 48).to(dtype)
    packed = PackedLinear.wrapping(linear)
    assert packed.weight is linear.weight and packed.bias is linear.bias  # shared parameters, not copies
    for shape in [(20, 64), (3, 20, 64), (1, 64)]:
        x = torch.randn(*shape).to(dtype)
        with torch.inference_mode():
            assert (packed(x).float() - linear(x).float()).abs().max() <= tolerance
    # The packed path ran where this CPU can pack the dtype (bf16 needs AVX-512 or AVX-NE-CONVERT); elsewhere the
    # layer falls back to nn.Linear's path instead of raising.
    assert (packed._packed is not None) == packing_supports(dtype)


@needs_onednn
def test_packed_linear_follows_weight_updates_and_keeps_the_state_dict():
    linear = nn.Linear(16, 8)
    packed = PackedLinear.wrapping(linear)
    assert packed.state_dict().keys() == linear.state_dict().keys()
    x = torch.randn(4, 16)
    with torch.no_grad():
        packed(x)
        packed.load_state_dict({"weight": torch.ones(8, 16), "bias": torch.zeros(8)})  # in-place copy: repacked
        assert torch.allclose(packed(x), x.sum(-1, keepdim=True).expand(4, 8), atol=1e-5)
    clone = copy.deepcopy(packed)  # copies carry weights only; the layout is rebuilt on first use
    with torch.no_grad():
        assert torch.allclose(clone(x), packed(x))


@needs_onednn
def test_packed_linear_trains_like_a_linear():
    """With gradients (training), the packed copy is bypassed: autograd sees nn.Linear's op."""
    packed = PackedLinear.wrapping(nn.Linear(16, 8))
    packed(torch.randn(4, 16)).sum().backward()
    assert packed.weight.grad is not None and packed._packed is None


@needs_onednn
def test_heads_get_their_dtypes_and_the_backbone_is_untouched():
    model = tiny_model().eval()
    packed = apply_inference_precision(model, head_dtype=F32, decoder_dtype=BF16, pack=True)
    decoder = model.diffusion_decoder
    per_mode = {id(p) for m in decoder.per_mode_modules() for p in m.parameters()}
    for p in decoder.parameters():
        assert p.dtype == (BF16 if id(p) in per_mode else F32)
    assert {p.dtype for p in model.action_decoder.parameters()} == {F32}
    assert {p.dtype for p in model.llm.parameters()} == {F32}
    # fp32 matrix-vector products are not packed (MKL's sgemv was faster); the per-mode GEMMs are.
    assert isinstance(decoder.layers[0].ffn[0], PackedLinear)
    assert not isinstance(decoder.bottleneck.net[0], PackedLinear)
    assert not isinstance(model.action_decoder.lateral[0], PackedLinear)
    assert packed == sum(isinstance(m, PackedLinear) for m in model.modules()) > 0


@needs_onednn
@pytest.mark.parametrize("head_dtype, decoder_dtype, pack, tolerance, overrides", [
    (F32, F32, True, 1e-4, []),     # packing alone: same fp32 math, another kernel
    (F32, BF16, True, 0.05, []),    # bf16 modes: ~5 mm on ~18 m trajectories here
    (BF16, BF16, True, 0.05, []),
    (F32, BF16, True, 0.05, ["model.diffusion.context=query_tokens"]),  # real attention, fp32 kv / bf16 queries
    (BF16, F32, True, 0.05, ["model.diffusion.bottleneck=bypass"]),      # no bottleneck weights to take a dtype from
])
def test_predictions_stay_close_to_fp32_and_come_back_float32(head_dtype, decoder_dtype, pack, tolerance, overrides):
    reference = tiny_model(overrides).eval()
    model = copy.deepcopy(reference)
    apply_inference_precision(model, head_dtype, decoder_dtype, pack)
    features, _ = random_batch(reference)
    with torch.inference_mode():
        ours = model.predict(features, torch.Generator().manual_seed(0))
        theirs = reference.predict(features, torch.Generator().manual_seed(0))
    for key in ("modes", "mode_scores", "action_probs", "trajectory"):
        assert ours[key].dtype == torch.float32
    assert (ours["modes"] - theirs["modes"]).abs().max() <= tolerance
    assert (ours["action_probs"] - theirs["action_probs"]).abs().max() <= max(tolerance, 1e-5)


def test_without_onednn_packing_is_a_no_op(monkeypatch):
    monkeypatch.setattr(inference_precision, "packing_available", lambda: False)
    module = nn.Sequential(nn.Linear(4, 4), nn.ReLU(), nn.Linear(4, 2))
    assert pack_linears(module) == 0 and type(module[0]) is nn.Linear


def test_regression_heads_alone_can_be_prepared():
    """A bare head module (what the latency benchmark times for LMDrive) is cast and packed as one part."""
    model = tiny_model(["model.kind=regression"]).regression_heads
    apply_inference_precision(model, head_dtype=BF16, pack=packing_available())
    assert {p.dtype for p in model.parameters()} == {BF16}
    with torch.inference_mode():
        assert model(torch.randn(3, model.waypoints[0].in_features))["waypoints"].shape == (3, 5, 2)


def test_unknown_dtype_names_the_config_key():
    with pytest.raises(ConfigError, match="agent.inference.head_dtype"):
        resolve_dtype("float16", "agent.inference.head_dtype")
