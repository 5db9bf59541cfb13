"""Contract C3 on the tiny config: output shapes, causal readout, masking, gradients, seeded inference."""

from __future__ import annotations

import pytest
import torch
from test_model_support import one_torch_thread, random_batch, tiny_cfg, tiny_model  # noqa: F401

from lad_drive.errors import ConfigError
from lad_drive.models import model_from_checkpoint


@pytest.fixture(scope="module")
def model():
    return tiny_model()


@pytest.fixture(scope="module")
def batch(model):
    return random_batch(model)


def test_predict_shapes_follow_contract_c3(model, batch):
    features, _ = batch
    out = model.predict(features)
    k = model.anchors.shape[0]
    assert out["trajectory"].shape == (2, 5, 5, 2)
    assert out["modes"].shape == (2, 5, k, 5, 2)
    assert out["mode_scores"].shape == (2, 5, k)
    assert out["action_probs"].shape == (2, 5, 6)
    valid = features["frame_mask"]
    torch.testing.assert_close(out["mode_scores"][valid].sum(-1), torch.ones(int(valid.sum())))
    torch.testing.assert_close(out["action_probs"][valid].sum(-1), torch.ones(int(valid.sum())))
    assert (out["trajectory"][~valid] == 0).all(), "padded frames carry no prediction"
    best = out["mode_scores"].argmax(-1)
    torch.testing.assert_close(out["trajectory"][0, 0], out["modes"][0, 0, best[0, 0]])


def test_training_loss_terms_sum_to_loss(model, batch):
    out = model.training_loss(*batch, lambda_action=0.5)
    assert set(out) == {"loss_wp", "loss_cls", "loss_action", "loss"}
    torch.testing.assert_close(out["loss"], out["loss_wp"] + out["loss_cls"] + out["loss_action"])
    assert model.training_loss(*batch, lambda_action=0.0)["loss_action"] == 0


def test_readout_is_causal(model, batch):
    """Changing frame 3 changes frames ≥ 3 only: frame j sees the instruction and frames ≤ j."""
    features, _ = batch
    tokens = model.encode_frames(features)
    altered = tokens.clone()
    altered[:, 3] += torch.randn_like(altered[:, 3])
    with torch.no_grad():
        before, _ = model._backbone({**features, "vision_tokens": tokens})
        after, _ = model._backbone({**features, "vision_tokens": altered})
    torch.testing.assert_close(before[:, :3], after[:, :3])
    assert not torch.allclose(before[0, 3], after[0, 3])


def test_instruction_conditions_every_frame(model, batch):
    features, _ = batch
    other = model.tokenizer.encode_batch(["Go straight.", "Go straight."])
    with torch.no_grad():
        a, _ = model._backbone(features)
        b, _ = model._backbone({**features, "instruction_ids": other[0], "instruction_mask": other[1]})
    assert not torch.allclose(a[0, 0], b[0, 0])


def test_precomputed_vision_tokens_skip_the_encoder(model, batch):
    features, _ = batch
    tokens = model.encode_frames(features)
    assert tokens.shape == (2, 5, model.vision_encoder.num_tokens, model.vision_encoder.embed_dim)
    cached = {k: v for k, v in features.items() if not k.startswith(("rgb_", "lidar"))}
    a = model.predict(features)["trajectory"]
    b = model.predict({**cached, "vision_tokens": tokens})["trajectory"]
    torch.testing.assert_close(a, b)


def test_chunked_encoding_matches_one_pass(batch):
    one = tiny_model(["model.vision_encoder.chunk_size=64"])
    chunked = tiny_model(["model.vision_encoder.chunk_size=2"])
    torch.testing.assert_close(one.encode_frames(batch[0]), chunked.encode_frames(batch[0]))


def test_padded_frames_and_masked_waypoints_contribute_nothing(model, batch):
    features, targets = batch
    torch.manual_seed(1)
    ref = model.training_loss(features, targets, 1.0)
    garbage = {k: v.clone() for k, v in targets.items()}
    garbage["waypoints"][~features["frame_mask"]] = 1e4
    garbage["waypoint_mask"][0, 0, 4] = False
    garbage["waypoints"][0, 0, 4] = 1e4
    ref_masked = {k: v.clone() for k, v in targets.items()}
    ref_masked["waypoint_mask"][0, 0, 4] = False
    torch.manual_seed(1)
    a = model.training_loss(features, ref_masked, 1.0)
    torch.manual_seed(1)
    b = model.training_loss(features, garbage, 1.0)
    torch.testing.assert_close(a["loss"], b["loss"])
    assert torch.isfinite(ref["loss"])


def test_batch_without_valid_waypoints_gives_zero_planning_loss(model, batch):
    features, targets = batch
    masked = {**targets, "waypoint_mask": torch.zeros_like(targets["waypoint_mask"])}
    out = model.training_loss(features, masked, lambda_action=1.0)
    assert out["loss_wp"] == 0 and out["loss_cls"] == 0 and out["loss_action"] > 0
    out["loss"].backward()
    model.zero_grad()


def test_gradients_reach_bottleneck_state_intent_and_action_decoder(model, batch):
    model.zero_grad()
    model.training_loss(*batch, lambda_action=0.0)["loss"].backward()
    dec = model.diffusion_decoder
    for name, module in [("bottleneck", dec.bottleneck), ("state_intent", dec.state_intent),
                         ("action_decoder", model.action_decoder), ("qformer", model.qformer)]:
        grads = [p.grad for p in module.parameters() if p.grad is not None]
        assert grads and any(g.abs().sum() > 0 for g in grads), f"no gradient reaches {name}"
    assert all(p.grad is None for p in model.vision_encoder.parameters()), "the encoder is frozen"
    assert all(p.grad is None for p in model.llm.parameters()), "the LLM is frozen"
    model.zero_grad()


def test_frozen_parts_stay_in_eval_mode(model):
    model.train()
    assert model.training and not model.vision_encoder.training and not model.llm.training


def test_seeded_inference_is_deterministic(model, batch):
    features, _ = batch
    a = model.predict(features, generator=torch.Generator().manual_seed(7))["modes"]
    b = model.predict(features, generator=torch.Generator().manual_seed(7))["modes"]
    c = model.predict(features, generator=torch.Generator().manual_seed(8))["modes"]
    torch.testing.assert_close(a, b)
    assert not torch.allclose(a, c)
    torch.testing.assert_close(model.predict(features)["modes"], model.predict(features)["modes"])


def test_regression_baseline_has_one_mode_and_the_lmdrive_loss(batch):
    reg = tiny_model(["model.kind=regression"])
    out = reg.predict(batch[0])
    assert out["modes"].shape == (2, 5, 1, 5, 2) and (out["mode_scores"][batch[0]["frame_mask"]] == 1).all()
    assert set(reg.training_loss(*batch, lambda_action=1.0)) == {"loss_wp", "loss_end", "loss_action", "loss"}


@pytest.mark.parametrize(
    "overrides",
    [
        ["model.diffusion.state_intent.use_lateral=false", "model.diffusion.state_intent.use_ego=false"],
        ["model.diffusion.state_intent.use_ego=false"],
        ["model.diffusion.state_intent.use_lateral=false"],
        ["model.action_decoder.longitudinal=true", "model.diffusion.state_intent.use_longitudinal=true"],
        ["model.diffusion.bottleneck=bypass"],
    ],
    ids=["diffusion", "+ego", "+lat", "+lat+long+ego", "bypass"],
)
def test_ablation_variants_train_and_predict(batch, overrides):
    variant = tiny_model(overrides)
    losses = variant.training_loss(*batch, lambda_action=1.0)
    losses["loss"].backward()
    out = variant.predict(batch[0])
    assert out["trajectory"].shape == (2, 5, 5, 2)
    if "model.action_decoder.longitudinal=true" in overrides:
        assert out["longitudinal_probs"].shape == (2, 5, 4) and "loss_longitudinal" in losses
    if "model.diffusion.bottleneck=bypass" in overrides:
        assert variant.diffusion_decoder.d_model == variant.llm.hidden_size


def test_longitudinal_intent_needs_the_longitudinal_head():
    with pytest.raises(ConfigError, match="model.action_decoder.longitudinal"):
        tiny_model(["model.diffusion.state_intent.use_longitudinal=true"])


def test_checkpoint_round_trip_restores_predictions(model, batch):
    restored = model_from_checkpoint(model.hyperparameters(), model.state_dict())
    restored.train(model.training)
    torch.testing.assert_close(restored.predict(batch[0])["modes"], model.predict(batch[0])["modes"])
    assert restored.tokenizer.vocab == model.tokenizer.vocab


def test_last_frame_only_decodes_the_newest_valid_frame(model, batch):
    """The agent's fast path: same readout (causal LLM), heads run on each clip's newest valid frame only."""
    features, _ = batch
    valid = features["frame_mask"]
    last_index = torch.where(valid, torch.arange(valid.shape[1]), -1).amax(dim=1)
    full = model.predict(features, generator=torch.Generator().manual_seed(3))
    fast = model.predict(features, generator=torch.Generator().manual_seed(3), last_frame_only=True)
    assert fast["trajectory"].shape == (valid.shape[0], 1, 5, 2)
    rows = torch.arange(valid.shape[0])
    torch.testing.assert_close(fast["action_probs"][:, 0], full["action_probs"][rows, last_index])
    # Deterministic-noise comparison: modes differ only through the noise draw, so compare with zero noise.
    model.deterministic, saved = True, model.deterministic
    try:
        torch.testing.assert_close(model.predict(features, last_frame_only=True)["modes"][:, 0],
                                   model.predict(features)["modes"][rows, last_index])
    finally:
        model.deterministic = saved


def test_predict_runs_in_eval_mode_and_gives_back_the_mode_it_found(model, batch):
    """A training model predicts without dropout and is training again afterwards; a model in eval mode (the
    agent's) is left as it is, with the same prediction."""
    features, _ = batch
    model.train()
    during_training = model.predict(features, generator=torch.Generator().manual_seed(3))["modes"]
    assert model.training and not model.llm.training
    model.eval()
    in_eval = model.predict(features, generator=torch.Generator().manual_seed(3))["modes"]
    assert not model.training and not any(m.training for m in model.modules())
    torch.testing.assert_close(during_training, in_eval, rtol=0, atol=0)


def test_a_model_config_saved_before_the_qformer_attention_key_builds_with_sdpa():
    from omegaconf import OmegaConf

    from lad_drive.models import WordTokenizer, build_model

    cfg = OmegaConf.to_container(tiny_cfg())  # a plain tree, as a checkpoint carries it
    del cfg["qformer"]["attn_implementation"]
    old = build_model(OmegaConf.create(cfg), tokenizer=WordTokenizer.from_texts(["go"], max_length=8))
    assert old.qformer.qformer.config._attn_implementation == "sdpa"
