"""Checkpoint interop, tested from the manifests (random state dicts with the real keys and shapes)."""

from __future__ import annotations

import pytest
import torch
from safetensors.torch import load_file, save_file
from test_model_support import one_torch_thread, tiny_cfg  # noqa: F401
from transformers import LlamaConfig, LlamaForCausalLM, LlamaModel

from lad_drive.config import compose
from lad_drive.errors import ConfigError
from lad_drive.models import build_model
from lad_drive.models.checkpoints import (
    BACKBONE_ALIAS_PREFIX,
    llama_state_to_model,
    load_lmdrive_vision_encoder,
    load_upstream_lad_drive,
    read_manifest,
    read_state_dict,
)
from lad_drive.models.diffusion_decoder import DiffusionDecoder
from lad_drive.models.heads import ActionDecoder
from lad_drive.models.llm import LanguageModel
from lad_drive.models.vision import LMDriveVisionEncoder


def random_state(manifest: str, device: str = "cpu", seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    if device == "meta":
        return {k: torch.empty(shape, device="meta") for k, shape in read_manifest(manifest)}
    return {k: (torch.randint(0, 5, shape, generator=g) if k.endswith("num_batches_tracked")
                else torch.rand(shape, generator=g) + 0.5) for k, shape in read_manifest(manifest)}


def encoder_file_state(seed: int = 0) -> dict[str, torch.Tensor]:
    """Like the real file: the aliased ResNet holds the same tensors under both prefixes."""
    state = random_state("lmdrive_vision_encoder_r50", seed=seed)
    state.update({BACKBONE_ALIAS_PREFIX + k[len("rgb_backbone."):]: v for k, v in state.items()
                  if k.startswith("rgb_backbone.")})
    return state


@pytest.fixture(scope="module")
def paper_cfg():
    return compose(["model=paper"]).model


@pytest.fixture(scope="module")
def encoder(paper_cfg):
    torch.manual_seed(0)
    return LMDriveVisionEncoder(paper_cfg.vision_encoder).eval()


def test_lmdrive_encoder_state_dict_is_the_manifest(encoder):
    ours = [(k, tuple(v.shape)) for k, v in encoder.state_dict().items()]
    assert sorted(ours) == sorted(read_manifest("lmdrive_vision_encoder_r50"))


def test_lmdrive_checkpoint_loads_strictly_and_encodes_106_tokens(encoder):
    state = encoder_file_state()
    report = load_lmdrive_vision_encoder(encoder, {"state_dict": state})
    assert report.ok and report.loaded == 888
    torch.testing.assert_close(encoder.decoder.norm.weight, state["decoder.norm.weight"])
    frame = {"rgb_front": torch.randn(1, 3, 96, 96), "lidar": torch.randn(1, 500, 4) * 10,
             "lidar_num_points": torch.tensor([500]), "speed": torch.tensor([3.0])}
    frame.update({f"rgb_{v}": torch.randn(1, 3, 64, 64) for v in ("left", "right", "rear", "center")})
    with torch.no_grad():
        assert encoder(frame).shape == (1, 106, 256)


def test_file_with_one_resnet_prefix_fills_the_alias(encoder):
    state = {k: v for k, v in random_state("lmdrive_vision_encoder_r50", seed=1).items()
             if not k.startswith(BACKBONE_ALIAS_PREFIX)}
    report = load_lmdrive_vision_encoder(encoder, {"state_dict": state})
    assert report.ok and any("filled" in note for note in report.notes)


def test_differing_resnet_copies_are_refused(encoder):
    state = encoder_file_state(seed=2)
    state[BACKBONE_ALIAS_PREFIX + "conv1.0.weight"] = state["rgb_backbone.conv1.0.weight"] + 1
    with pytest.raises(ConfigError, match="ResNet copies"):
        load_lmdrive_vision_encoder(encoder, {"state_dict": state})


def test_checkpoint_files_are_read_with_weights_only(tmp_path):
    path = tmp_path / "small.pth.tar"
    torch.save({"state_dict": {"w": torch.ones(2)}, "epoch": 3}, path)
    assert read_state_dict(path, "state_dict").keys() == {"w"}
    with pytest.raises(ConfigError, match="not found"):
        read_state_dict(tmp_path / "missing.pth")


def test_missing_key_is_listed(encoder):
    state = encoder_file_state(seed=3)
    del state["velocity_fc.bias"]
    with pytest.raises(ConfigError, match="velocity_fc.bias"):
        load_lmdrive_vision_encoder(encoder, {"state_dict": state})


def test_llava_folder_keys_load_and_extras_are_ignored_by_name(paper_cfg):
    arch = {k: v for k, v in paper_cfg.llm.architecture.items() if v is not None}  # rope_theta None: the default
    with torch.device("meta"):
        llm = LlamaModel(LlamaConfig(vocab_size=32001, **arch))
    state = {**random_state("llava_v15_7b_llama", "meta"), **random_state("llava_v15_7b_extra_keys", "meta")}
    report = llama_state_to_model(state, llm)
    assert report.ok and report.loaded == len(llm.state_dict())
    ignored = {reason.split(" ")[0]: len(keys) for reason, keys in report.ignored.items()}
    assert ignored == {"language-model": 1, "LLaVA": 4, "rotary": 32}
    assert llm.embed_tokens.weight.shape == (32001, 4096) and "32000 → 32001" in report.summary()


def test_local_llama_folder_round_trip(tmp_path):
    cfg = tiny_cfg(["model.llm.source=pretrained", f"model.llm.path={tmp_path}"]).llm
    arch = {k: v for k, v in cfg.architecture.items() if v is not None}  # rope_theta None: LlamaConfig's default
    torch.manual_seed(0)
    source = LlamaForCausalLM(LlamaConfig(vocab_size=50, **arch))
    source.save_pretrained(tmp_path)
    shard = next(tmp_path.glob("*.safetensors"))
    tensors = load_file(str(shard))
    tensors["model.mm_projector.0.weight"] = torch.zeros(arch["hidden_size"], 8)
    save_file(tensors, str(shard), metadata={"format": "pt"})
    llm = LanguageModel(cfg, vocab_size=51, pad_token_id=50)
    assert llm.load_report.ok and "LLaVA multimodal projector (CLIP features are not used)" in llm.load_report.ignored
    torch.testing.assert_close(llm.model.layers[1].mlp.up_proj.weight, source.model.layers[1].mlp.up_proj.weight)
    assert llm.model.embed_tokens.weight.shape[0] == 51


def test_missing_llm_folder_names_the_config_key(tmp_path):
    cfg = tiny_cfg(["model.llm.source=pretrained", f"model.llm.path={tmp_path / 'nope'}"]).llm
    with pytest.raises(ConfigError, match="model.llm.path or LAD_LLM_PATH"):
        LanguageModel(cfg, vocab_size=10, pad_token_id=0)


def test_released_lad_drive_checkpoint_maps_onto_the_paper_model(paper_cfg):
    cfg = compose(["model=paper", "model.diffusion.upstream_parity=true"]).model
    with torch.device("meta"):
        model = build_model(cfg)
    report = load_upstream_lad_drive(model, {"model": random_state("lad_drive_trainable_d512", "meta")})
    assert report.ok and report.loaded == 989 - 561 - 1
    ignored = {reason.split(" ")[0]: len(keys) for reason, keys in report.ignored.items()}
    assert ignored == {"frozen": 561, "position-id": 1}


def test_released_decoder_weights_land_in_the_right_tensors(paper_cfg):
    """Real tensors for the decoder part (32M values): every mapped key carries its values."""

    class Heads(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.action_decoder = ActionDecoder(paper_cfg.action_decoder, 4096)
            self.diffusion_decoder = DiffusionDecoder(paper_cfg.diffusion, 4096, 9, upstream_parity=True)

    heads = Heads()
    decoder_prefixes = ("command_predictor", "llm_to_diff", "ego_status_fc", "plan_anchor_encoder", "time_mlp",
                        "diff_decoder")
    state = {k: v for k, v in random_state("lad_drive_trainable_d512").items() if k.startswith(decoder_prefixes)}
    report = load_upstream_lad_drive(heads, {"model": state})
    assert report.ok and report.loaded == len(state)
    torch.testing.assert_close(heads.diffusion_decoder.layers[1].offset_head.net[4].bias,
                               state["diff_decoder.layers.1.task_decoder.plan_reg_branch.4.bias"])
    torch.testing.assert_close(heads.diffusion_decoder.state_intent.net[0].weight, state["ego_status_fc.0.weight"])


def test_unknown_upstream_key_is_refused():
    model = torch.nn.Module()
    with pytest.raises(ConfigError, match="some_new_head.weight"):
        load_upstream_lad_drive(model, {"model": {"some_new_head.weight": torch.zeros(1)}})


def test_upstream_in_memory_encoder_is_ours(encoder):
    """Saved (trainable manifest) + dropped entries of the released model's ``visual_encoder`` = our encoder."""
    upstream = {k[len("visual_encoder."):]: shape
                for name in ("lad_drive_trainable_d512", "lad_drive_dropped_d512")
                for k, shape in read_manifest(name) if k.startswith("visual_encoder.")}
    ours = {k: tuple(v.shape) for k, v in encoder.state_dict().items()}
    assert upstream == ours
    dropped = dict(read_manifest("lad_drive_dropped_d512"))
    assert dropped["plan_anchor"] == (20, 5, 2)  # rebuilt from anchors.npy, our `anchors` buffer
