"""`model.init_from`: LMDrive's instruction-finetuned checkpoint initialises ln_vision, query_tokens, the Q-Former and
llm_proj (paper §IV-B), strictly; whatever else the file holds is skipped and reported by reason."""

from __future__ import annotations

import pytest
import torch
from test_model_checkpoints import random_state
from test_model_support import one_torch_thread, tiny_model  # noqa: F401

from lad_drive.config import compose
from lad_drive.errors import ConfigError
from lad_drive.models import build_model
from lad_drive.models.checkpoints import (
    UPSTREAM_INNER,
    UPSTREAM_PREFIXES,
    apply_init_from,
    load_lmdrive_checkpoint,
    read_manifest,
)

LMDRIVE_PREFIXES = ("Qformer.", "query_tokens", "ln_vision.", "llm_proj.", "visual_encoder.")


def lmdrive_names(our_state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Our Q-Former state under LMDrive's module names (LAVIS BERT inside ``Qformer.bert``)."""
    out = {}
    for key, value in our_state.items():
        for old, new in UPSTREAM_PREFIXES:
            if key.startswith(new):
                key = old + key[len(new):]
                for inner_old, inner_new in UPSTREAM_INNER:
                    key = key.replace(inner_new, inner_old)
                out[key] = value
                break
    return out


def test_lmdrive_manifest_keys_fill_the_paper_qformer(capsys):
    """Paper size, weightless: LMDrive's names (the upstream trainable manifest shares them) fill every Q-Former,
    query-token, ln_vision and llm_proj tensor; encoder entries, LMDrive's heads and LLM keys are reported skipped."""
    with torch.device("meta"):
        model = build_model(compose(["model=paper"]).model)
    state = {k: v for k, v in random_state("lad_drive_trainable_d512", "meta").items() if k.startswith(LMDRIVE_PREFIXES)}
    state.update({"waypoints_predictor.0.weight": torch.empty(4096, 4096, device="meta"),
                  "waypoints_predictor.2.weight": torch.empty(10, 4096, device="meta"),
                  "end_predictor.2.bias": torch.empty(2, device="meta"),
                  "llm_model.model.norm.weight": torch.empty(4096, device="meta")})
    report = load_lmdrive_checkpoint(model, {"model": state, "optimizer": {}, "epoch": 14})
    assert report.ok and report.loaded == len(model.qformer.state_dict())
    skipped = {reason.split(":")[0].split(" ")[0]: len(keys) for reason, keys in report.ignored.items()}
    assert skipped == {"vision": 561, "position-id": 1, "LMDrive's": 3, "frozen": 1}
    trainable_qformer = sum(torch.Size(shape).numel()
                            for k, shape in read_manifest("lad_drive_trainable_d512")
                            if k.startswith(LMDRIVE_PREFIXES[:4]) and "position_ids" not in k)
    assert trainable_qformer == sum(p.numel() for p in model.qformer.parameters())


@pytest.fixture
def lmdrive_file(tmp_path):
    """A checkpoint as LAVIS saves it (``model`` + optimizer, config, epoch), holding a tiny Q-Former's tensors
    under LMDrive's names plus entries LAD-Drive must skip."""
    source = tiny_model(seed=7)
    state = lmdrive_names({f"qformer.{k}": v for k, v in source.qformer.state_dict().items()})
    state["visual_encoder.rgb_backbone.bn1.running_mean"] = torch.zeros(4)
    state["waypoints_predictor.0.weight"] = torch.zeros(3, 3)
    state["Qformer.cls.predictions.bias"] = torch.zeros(5)
    state["some_lora.weight"] = torch.zeros(2)
    path = tmp_path / "lmdrive.pth"
    torch.save({"model": state, "optimizer": {}, "config": {"arch": "vicuna_drive"}, "epoch": 14}, path)
    return path, source, state


def test_init_from_loads_the_values_and_reports_the_rest(lmdrive_file):
    path, source, _ = lmdrive_file
    cfg = compose(["model=tiny", f"model.init_from={path}"]).model
    model = tiny_model(seed=0)
    assert not torch.equal(model.qformer.query_tokens, source.qformer.query_tokens)
    decoder_before = {k: v.clone() for k, v in model.diffusion_decoder.state_dict().items()}
    report = apply_init_from(model, cfg)
    assert report.ok and report.loaded == len(model.qformer.state_dict())
    for key, value in source.qformer.state_dict().items():
        torch.testing.assert_close(model.qformer.state_dict()[key], value, rtol=0, atol=0)
    assert all(torch.equal(model.diffusion_decoder.state_dict()[k], v) for k, v in decoder_before.items())
    skipped = {key for keys in report.ignored.values() for key in keys}
    assert skipped == {"visual_encoder.rgb_backbone.bn1.running_mean", "waypoints_predictor.0.weight",
                       "Qformer.cls.predictions.bias", "some_lora.weight"}
    assert apply_init_from(model, compose(["model=tiny"]).model) is None


def test_init_from_is_strict_on_the_keys_it_maps(lmdrive_file, tmp_path):
    path, _, state = lmdrive_file
    model = tiny_model(seed=0)
    partial = {k: v for k, v in state.items() if k != "llm_proj.weight"}
    with pytest.raises(ConfigError, match=r"model.init_from.*missing.*qformer.llm_proj.weight"):
        load_lmdrive_checkpoint(model, {"model": partial})
    wrong = dict(state, **{"query_tokens": torch.zeros(1, 4, 7)})
    with pytest.raises(ConfigError, match=r"mismatched.*qformer.query_tokens"):
        load_lmdrive_checkpoint(model, {"model": wrong})
    with pytest.raises(ConfigError, match="model.init_from"):
        load_lmdrive_checkpoint(model, tmp_path / "missing.pth")
