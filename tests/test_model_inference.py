"""The deployment path (lad_drive/models/inference.py): a trained model transformed for the agent computes what the
plain model computes — the conditioning once per frame, the single-key shortcut, only the confidences read, the heads'
dtypes (agent.inference.head_dtype / decoder_dtype) and packed weights (pack_weights) — and nothing about training
or checkpoints changes."""

from __future__ import annotations

import copy

import pytest
import torch
from test_model_support import one_torch_thread, random_batch, tiny_model  # noqa: F401
from torch import nn

from lad_drive.errors import ConfigError
from lad_drive.models import inference
from lad_drive.models.inference import (
    FastDiffusionDecoder,
    PackedLinear,
    cross_attend,
    pack_linears,
    packing_available,
    packing_supports,
    per_mode_modules,
    prepare_for_inference,
    resolve_dtype,
    single_key_value,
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
    packed = prepare_for_inference(model, head_dtype=F32, decoder_dtype=BF16, pack=True)
    decoder = model.diffusion_decoder
    per_mode = {id(p) for m in per_mode_modules(decoder) for p in m.parameters()}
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
    (F32, F32, False, 1e-5, []),    # the fast decoder alone: the same fp32 math, reused per frame
    (F32, F32, True, 1e-4, []),     # packing: same fp32 math, another kernel
    (F32, BF16, True, 0.05, []),    # bf16 modes: ~5 mm on ~18 m trajectories here
    (BF16, BF16, True, 0.05, []),
    (BF16, F32, True, 0.05, ["model.diffusion.bottleneck=bypass"]),      # no bottleneck weights to take a dtype from
])
def test_predictions_stay_close_to_fp32_and_come_back_float32(head_dtype, decoder_dtype, pack, tolerance, overrides):
    reference = tiny_model(overrides).eval()
    model = copy.deepcopy(reference)
    prepare_for_inference(model, head_dtype, decoder_dtype, pack)
    features, _ = random_batch(reference)
    with torch.inference_mode():
        ours = model.predict(features, torch.Generator().manual_seed(0))
        theirs = reference.predict(features, torch.Generator().manual_seed(0))
    for key in ("modes", "mode_scores", "action_probs", "trajectory"):
        assert ours[key].dtype == torch.float32
    assert (ours["modes"] - theirs["modes"]).abs().max() <= tolerance
    assert (ours["action_probs"] - theirs["action_probs"]).abs().max() <= max(tolerance, 1e-5)


def test_without_onednn_packing_is_a_no_op(monkeypatch):
    monkeypatch.setattr(inference, "packing_available", lambda: False)
    module = nn.Sequential(nn.Linear(4, 4), nn.ReLU(), nn.Linear(4, 2))
    assert pack_linears(module) == 0 and type(module[0]) is nn.Linear


def test_regression_heads_alone_can_be_prepared():
    """A bare head module (what the latency benchmark times for LMDrive) is cast and packed as one part."""
    model = tiny_model(["model.kind=regression"]).regression_heads
    prepare_for_inference(model, head_dtype=BF16, pack=packing_available())
    assert {p.dtype for p in model.parameters()} == {BF16}
    with torch.inference_mode():
        assert model(torch.randn(3, model.waypoints[0].in_features))["waypoints"].shape == (3, 5, 2)


def test_unknown_dtype_names_the_config_key():
    with pytest.raises(ConfigError, match="agent.inference.head_dtype"):
        resolve_dtype("float16", "agent.inference.head_dtype")


def test_single_key_shortcut_equals_real_attention():
    """With one key the attention weight is 1: the shortcut (precomputed once per frame, reused at both steps)
    is exactly nn.MultiheadAttention's output, for every query."""
    torch.manual_seed(0)
    attention = torch.nn.MultiheadAttention(16, 4, batch_first=True).eval()
    query, kv = torch.randn(3, 7, 16), torch.randn(3, 1, 16)
    expected = attention(query, kv, kv, need_weights=False)[0]
    torch.testing.assert_close(cross_attend(attention, query, kv, single_key_value(attention, kv)), expected)
    torch.testing.assert_close(cross_attend(attention, query, kv), expected)  # no value given: real attention
    assert single_key_value(attention, torch.randn(3, 2, 16)) is None  # two keys: real attention
    assert single_key_value(attention.train(), kv) is None  # training: dropout inside attention


def test_the_fast_decoder_conditions_once_per_frame_and_scores_only_the_final_step():
    reference = tiny_model().eval()
    model = copy.deepcopy(reference)
    prepare_for_inference(model)
    decoder = model.diffusion_decoder
    assert isinstance(decoder, FastDiffusionDecoder)
    assert decoder.state_dict().keys() == reference.diffusion_decoder.state_dict().keys()
    features, _ = random_batch(model)
    calls, scored = [], []
    decoder.bottleneck.register_forward_hook(lambda *args: calls.append(1))
    decoder.register_forward_hook(lambda mod, args, out: scored.append([c is not None for _, c in out]))
    with torch.inference_mode():
        ours = model.predict(features, torch.Generator().manual_seed(0))
        theirs = reference.predict(features, torch.Generator().manual_seed(0))
    assert len(calls) == 1  # the bottleneck (and z_si, attention values) ran once for both denoising steps
    assert scored == [[False, False], [False, True]]  # only the last layer of the last step scores its modes
    for key in ("modes", "mode_scores", "trajectory"):
        torch.testing.assert_close(ours[key], theirs[key])


def test_the_fast_decoder_trains_like_the_plain_one():
    """A prepared model put back in training takes the plain decoder's path (gradients, every confidence)."""
    model = tiny_model()
    prepare_for_inference(model)
    features, targets = random_batch(model)
    losses = model.training_loss(features, targets, lambda_action=1.0)
    losses["loss"].backward()
    assert model.diffusion_decoder.layers[0].confidence_head.net[0].weight.grad is not None
