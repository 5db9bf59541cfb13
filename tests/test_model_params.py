"""Parameter counts (`lad-eval params`) and paper-sized shapes, built on the meta device or at reduced depth."""

from __future__ import annotations

import json

import torch
from test_model_support import one_torch_thread  # noqa: F401

from lad_drive.cli.evaluate import main as lad_eval
from lad_drive.config import compose
from lad_drive.models.diffusion_decoder import DiffusionDecoder
from lad_drive.models.heads import ActionDecoder
from lad_drive.models.qformer import InstructionQFormer


def params_json(capsys, *argv) -> dict:
    assert lad_eval(["params", *argv]) == 0
    return json.loads(capsys.readouterr().out)


def test_paper_decoder_figures(capsys):
    """Action + diffusion decoder at d = 512 on a 4096-d state: the paper's 32.13M (upstream 32,126,492);
    LMDrive's regression heads 33.61M. The trainable total equals the released checkpoint's 211,458,332."""
    out = params_json(capsys, "paper")
    assert out["action_plus_diffusion_decoder"] == 32_126_492
    assert out["action_plus_diffusion_decoder_millions"] == 32.13
    assert out["components"]["regression_heads"] == 33_611_788
    assert out["components"]["vision_encoder"] == 31_318_862
    assert out["trainable"] == 211_458_332
    assert set(out["components"]) >= {"action_decoder", "diffusion_decoder", "regression_heads", "qformer",
                                      "vision_encoder", "llm"}


def test_latent_dim_override_shrinks_the_decoder(capsys):
    small = params_json(capsys, "paper", "model.diffusion.d_model=128")
    assert small["components"]["diffusion_decoder"] < 15_320_598
    assert small["components"]["action_decoder"] == 16_805_894


def test_unknown_experiment_is_a_one_line_error(capsys):
    assert lad_eval(["params", "no_such_experiment"]) == 2
    assert "unknown experiment" in capsys.readouterr().err


def test_paper_sized_qformer_and_decoders_produce_contract_shapes():
    cfg = compose(["model=paper", "model.qformer.num_layers=2"]).model
    torch.manual_seed(0)
    qformer = InstructionQFormer(cfg.qformer, 256, 4096, vocab_size=32001, pad_token_id=32000).eval()
    with torch.no_grad():
        tokens = qformer(torch.randn(3, 106, 256), torch.randint(0, 32000, (3, 12)), torch.ones(3, 12, dtype=torch.bool))
    assert tokens.shape == (3, 4, 4096)
    action = ActionDecoder(cfg.action_decoder, 4096)
    decoder = DiffusionDecoder(cfg.diffusion, 4096, 9, upstream_parity=False).eval()
    with torch.no_grad():
        logits = action(torch.randn(3, 4096))["lateral_logits"]
        outs = decoder(torch.randn(3, 20, 5, 2), torch.full((3,), 50), torch.randn(3, 1, 4096), torch.randn(3, 9))
    assert logits.shape == (3, 6)
    assert len(outs) == 2 and outs[-1][0].shape == (3, 20, 5, 2) and outs[-1][1].shape == (3, 20)


def test_the_decoder_attends_over_one_context_token():
    from test_model_support import random_batch, tiny_model

    model = tiny_model()
    features, _ = random_batch(model, batch=1, frames=2)
    seen = []
    # The decoder's context argument holds the attended tokens (one call per denoising step).
    model.diffusion_decoder.register_forward_pre_hook(lambda mod, args: seen.append(args[2].shape[1]))
    model.predict(features)
    assert seen == [1, 1]  # the paper's h′: the readout as one token
