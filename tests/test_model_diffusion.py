"""Truncated diffusion: the two real DDIM updates, training timesteps, normalisation without anchor clipping,
closest-anchor matching, and the upstream-parity switch."""

from __future__ import annotations

import pytest
import torch
from diffusers import DDIMScheduler
from test_model_support import one_torch_thread, random_batch, tiny_cfg, tiny_model  # noqa: F401

from lad_drive.errors import ConfigError
from lad_drive.models import losses
from lad_drive.models.diffusion_decoder import RefinementLayer
from lad_drive.models.truncated_diffusion import TruncatedDDIM


def schedule(parity: bool) -> TruncatedDDIM:
    return TruncatedDDIM(tiny_cfg().diffusion.schedule, upstream_parity=parity)


def test_inference_makes_two_real_ddim_updates():
    """t_trunc → t_trunc/2 → 0: each decoder call's timestep equals its input's noise level."""
    assert schedule(False).inference_timesteps() == [(50, 25), (25, 0)]


def test_upstream_parity_reproduces_50_0_with_100_scheduler_steps():
    """The released roll: call at 50 (lands on 40), then a call labelled 0 that returns x̂0."""
    assert schedule(True).inference_timesteps() == [(50, 40), (0, -10)]


@pytest.mark.parametrize("parity, num_inference_steps", [(False, 40), (True, 100)])
def test_ddim_update_equals_diffusers_step(parity, num_inference_steps):
    sched = schedule(parity)
    reference = DDIMScheduler(num_train_timesteps=1000, beta_schedule="scaled_linear", prediction_type="sample")
    reference.set_timesteps(num_inference_steps)
    g = torch.Generator().manual_seed(0)
    z, x0 = torch.randn(3, 20, 5, 2, generator=g) * 0.5, torch.randn(3, 20, 5, 2, generator=g) * 0.7
    for t, t_next in sched.inference_timesteps():
        ours = sched.ddim_update(x0, z, t, t_next)
        theirs = reference.step(x0, t, z).prev_sample
        torch.testing.assert_close(ours, theirs)


def test_training_timesteps_include_t_trunc_only_in_the_default():
    g = torch.Generator().manual_seed(0)
    default = schedule(False).sample_training_timesteps(20000, "cpu", g)
    parity = schedule(True).sample_training_timesteps(20000, "cpu", g)
    assert default.min() == 0 and default.max() == 50
    assert parity.max() == 49


def test_decoder_is_called_twice_with_matching_timesteps():
    model = tiny_model()
    features, _ = random_batch(model)
    seen = []
    hook = model.diffusion_decoder.register_forward_pre_hook(lambda mod, args: seen.append(args[1].unique().tolist()))
    model.predict(features)
    hook.remove()
    assert seen == [[50], [25]]


def test_anchors_are_never_clipped():
    """Anchors far outside the released box keep their shape: the box comes from the anchor statistics."""
    anchors = torch.zeros(4, 5, 2)
    anchors[:, :, 0] = torch.linspace(0, 40, 5)
    anchors[1, :, 1] = torch.linspace(0, 15, 5)  # a sharp left turn
    anchors[2, :, 1] = -torch.linspace(0, 15, 5)
    stats = {"normalisation": {"low": [-1.0, -16.0], "high": [41.0, 16.0]}}
    model = tiny_model(["model.diffusion.deterministic=true"], anchors=anchors, anchor_stats=stats)
    normed = model._normalise(model.anchors)
    assert normed.abs().max() <= 1
    torch.testing.assert_close(model._denormalise(normed), anchors)
    # Zero-noise start at t_trunc: only the √ᾱ shrink towards the box centre, no clamp.
    t = torch.full((4,), 50)
    start = model._denormalise(model.schedule.clip(model.schedule.add_noise(normed, t, torch.zeros_like(normed))))
    assert (start - anchors).abs().max() < 0.3


def test_anchor_outside_the_box_is_a_config_error():
    stats = {"normalisation": {"low": [-1.0, -1.0], "high": [1.0, 1.0]}}
    with pytest.raises(ConfigError, match="anchor_stats.json"):
        tiny_model(anchors=torch.full((2, 5, 2), 5.0), anchor_stats=stats)


def test_closest_anchor_uses_valid_waypoints_only():
    anchors = torch.stack([torch.zeros(5, 2), torch.ones(5, 2) * 3])
    gt = torch.zeros(2, 5, 2)
    gt[1, :2] = 3.0
    gt[1, 2:] = 100.0  # beyond the route end, masked
    mask = torch.ones(2, 5, dtype=torch.bool)
    mask[1, 2:] = False
    assert losses.closest_anchor(anchors, gt, mask).tolist() == [0, 1]


def test_planning_loss_supervises_the_positive_mode():
    gt = torch.zeros(1, 5, 2)
    points = torch.full((1, 3, 5, 2), 9.0)
    points[0, 1] = 1.0  # the positive mode is off by 1 m everywhere; the others do not count
    logits = torch.zeros(1, 3)
    cfg = tiny_cfg().loss
    out = losses.planning_loss([(points, logits)], torch.tensor([1]), gt, torch.ones(1, 5, dtype=torch.bool), cfg)
    torch.testing.assert_close(out["loss_wp"], torch.tensor(8.0))
    expected_bce = torch.nn.functional.binary_cross_entropy_with_logits(logits, torch.tensor([[0.0, 1.0, 0.0]]))
    torch.testing.assert_close(out["loss_cls"], 10 * expected_bce)


def test_focal_option_down_weights_easy_negatives():
    logits = torch.tensor([[-6.0, 4.0, -6.0]])
    positive = torch.tensor([1])
    bce = losses.mode_classification(logits, positive, tiny_cfg().loss)
    focal = losses.mode_classification(logits, positive, tiny_cfg(["model.loss.focal=true"]).loss)
    assert 0 < focal < bce


@pytest.mark.parametrize("parity", [False, True])
def test_ffn_block_residual_follows_the_switch(parity):
    """Default LN(f + FFN(f)); upstream parity LN(FFN(f)) as in the released code."""
    torch.manual_seed(0)
    layer = RefinementLayer(tiny_cfg().diffusion, 16, use_state_intent=False, upstream_parity=parity).eval()
    seen = {}
    layer.ffn.register_forward_hook(lambda mod, args, out: seen.update(ffn_in=args[0], ffn_out=out))
    layer.norm3.register_forward_pre_hook(lambda mod, args: seen.update(norm_in=args[0]))
    layer(torch.randn(2, 3, 16), torch.randn(2, 1, 16), None, torch.randn(2, 16), torch.zeros(2, 3, 5, 2))
    expected = seen["ffn_out"] if parity else seen["ffn_in"] + seen["ffn_out"]
    torch.testing.assert_close(seen["norm_in"], expected)


def test_upstream_parity_uses_the_released_box_and_frame():
    model = tiny_model(["model.diffusion.upstream_parity=true"])
    features, targets = random_batch(model)
    torch.testing.assert_close(model.normaliser.low, torch.tensor([-2.5, -11.5]))
    # The released box (LMDrive frame: x right, y = -forward) maps 11.5 m forward / 2.5 m left to the corner.
    torch.testing.assert_close(model._normalise(torch.tensor([[11.5, 2.5]])), torch.tensor([[-1.0, -1.0]]))
    seen = []
    hook = model.diffusion_decoder.register_forward_pre_hook(lambda mod, args: seen.append(args[1].unique().tolist()))
    out = model.predict(features)
    hook.remove()
    assert seen == [[50], [0]] and out["trajectory"].shape == (2, 5, 5, 2)
    assert torch.isfinite(model.training_loss(features, targets, 1.0)["loss"])


@pytest.mark.parametrize("parity", [False, True])
def test_frame_changes_and_normalisation_stay_float32_under_bf16_autocast(parity):
    """Training runs under bf16 autocast; the metre-valued frame changes must not be rounded to bf16 there."""
    model = tiny_model([f"model.diffusion.upstream_parity={str(parity).lower()}"])
    points = torch.randn(2, 20, 5, 2) * 30.0
    reference = model._normalise(points)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        z = model._normalise(points)
        back = model._denormalise(z)
    assert z.dtype == torch.float32 and back.dtype == torch.float32
    torch.testing.assert_close(z, reference)
    torch.testing.assert_close(back, points, atol=1e-4, rtol=1e-5)
