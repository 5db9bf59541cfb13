"""``training.checkpoint.frozen_weights``: frozen parts loaded from files stay out of Lightning checkpoints.

At paper size the frozen 7B LLM and LMDrive encoder would otherwise fill every checkpoint. Here the tiny model's
small encoder is saved to a file and used via ``model.vision_encoder.checkpoint``: under ``auto`` its keys are left
out, loading rebuilds it from the file (hash verified) and predicts exactly like a self-contained (``keep``)
checkpoint of the same run; a changed or missing file is a one-line ConfigError naming file and config key. The
tiny config's random Llama cannot be rebuilt from anywhere, so ``auto`` keeps it and ``drop`` refuses.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
import torch
from test_training_system import micro_config

from lad_drive.errors import ConfigError

ENCODER_KEY = "model.vision_encoder.checkpoint"


def _fit(cfg, **kw):
    from lad_drive.training.fit import fit

    return fit(cfg, **kw)


def _save_encoder(cfg, path: Path, seed: int) -> Path:
    from lad_drive.models.vision import build_vision_encoder
    from lad_drive.training.pretrain_encoder import save_encoder

    torch.manual_seed(seed)
    return save_encoder(build_vision_encoder(cfg.model.vision_encoder), path, {"seed": seed})


def _config(root: Path, encoder: Path | None, policy: str = "auto", extra: list[str] | None = None):
    # No validation (not what is tested here); a frozen LLM, as every model with a pretrained LLM has (the embedded
    # recipe trains its random tiny one).
    overrides = [f"training.checkpoint.frozen_weights={policy}", "data.train_batches_per_epoch=1",
                 "+trainer.limit_val_batches=0", "model.llm.frozen=true", *(extra or [])]
    if encoder is not None:
        overrides.append(f"{ENCODER_KEY}={encoder}")
    return micro_config(root, overrides)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A 2-epoch micro run (file-backed encoder) saved under ``keep``, and the same run under ``auto`` interrupted
    after epoch 1 and resumed from its last.ckpt (which lacks the encoder) for epoch 2."""
    root = tmp_path_factory.mktemp("frozen")
    env = {"LAD_ROOT": str(root), "LAD_DATA_DIR": str(root / "data")}
    old = {k: os.environ.get(k) for k in (*env, "LAD_OUTPUT_DIR")}
    os.environ.update(env)
    try:
        encoder = _save_encoder(micro_config(root), root / "encoder" / "encoder.pt", seed=7)
        os.environ["LAD_OUTPUT_DIR"] = str(root / "outputs_keep")
        keep_cfg = _config(root, encoder, "keep")
        keep = _fit(keep_cfg)
        os.environ["LAD_OUTPUT_DIR"] = str(root / "outputs_auto")
        cfg = _config(root, encoder)
        first = _fit(cfg, max_epochs=1)
        auto = _fit(cfg, max_epochs=2, ckpt_path=first["last_ckpt"])
    finally:
        for k, v in old.items():
            os.environ.pop(k) if v is None else os.environ.__setitem__(k, v)
    return root, encoder, {"keep": (keep_cfg, keep), "auto": (cfg, auto), "first": (cfg, first)}


def _blob(path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=True)


def _val_batch(cfg, tokenizer):
    from lad_drive.data.datamodule import ClipDataModule

    dm = ClipDataModule(cfg.data, tokenizer, seed=0)
    dm.setup("validate")
    return next(iter(dm.val_dataloader()))


def test_auto_leaves_the_file_backed_encoder_out_and_records_its_hash(runs):
    from lad_drive.models.checkpoints import build_encoder, encoder_weights_sha256

    root, encoder, results = runs
    cfg, result = results["auto"]
    blob = _blob(result["last_ckpt"])
    keys = list(blob["state_dict"])
    assert not any(k.startswith("model.vision_encoder.") for k in keys), "the frozen encoder is in its file"
    assert any(k.startswith("model.llm.") for k in keys), "the random frozen LLM cannot be rebuilt: kept"
    record = blob["lad_frozen_weights"]
    assert record["policy"] == "auto" and len(record["dropped"]) == 1
    entry = record["dropped"][0]
    assert entry["prefix"] == "model.vision_encoder" and entry["config_key"] == ENCODER_KEY
    assert entry["path"] == str(encoder) and entry["num_tensors"] > 0
    assert entry["weights_sha256"] == encoder_weights_sha256(build_encoder(cfg.model))
    # The saved model config stays free of local paths; the source file is named by the frozen-weights plan.
    hp = blob["hyper_parameters"]
    assert hp["model_cfg"]["vision_encoder"]["checkpoint"] is None
    assert hp["frozen_sources"] == {"vision_encoder": {"config_key": ENCODER_KEY, "path": str(encoder)}}


def test_keep_stores_everything(runs):
    _, _, results = runs
    keep, auto = _blob(results["keep"][1]["last_ckpt"]), _blob(results["auto"][1]["last_ckpt"])
    assert keep["lad_frozen_weights"] == {"policy": "keep", "dropped": []}
    assert keep["hyper_parameters"]["frozen_sources"] == {}
    extra = set(keep["state_dict"]) - set(auto["state_dict"])
    assert extra and all(k.startswith("model.vision_encoder.") for k in extra)
    assert len(extra) == auto["lad_frozen_weights"]["dropped"][0]["num_tensors"]


def test_optimizer_state_only_covers_trainable_parameters(runs):
    """Frozen parameters are not in the optimiser at all, so dropping them leaves its state untouched."""
    from lad_drive.training.checkpoint import load_system

    _, _, results = runs
    system = load_system(results["auto"][1]["last_ckpt"])
    trainable = sum(1 for p in system.model.parameters() if p.requires_grad)
    for policy in ("auto", "keep"):
        (optimizer,) = _blob(results[policy][1]["last_ckpt"])["optimizer_states"]
        assert sum(len(g["params"]) for g in optimizer["param_groups"]) == trainable
        assert len(optimizer["state"]) == trainable


def test_resumed_and_rebuilt_checkpoint_equals_the_uninterrupted_full_one(runs):
    """Resume from a last.ckpt without the encoder reproduces the uninterrupted run, and loading the result
    (encoder rebuilt from its file) gives the same weights and predictions as the self-contained checkpoint."""
    from lad_drive.models.trained import load_model_from_checkpoint
    from lad_drive.training.checkpoint import load_system

    _, _, results = runs
    (cfg, auto), (_, keep) = results["auto"], results["keep"]
    assert auto["global_step"] == keep["global_step"] == 2
    rebuilt, full = load_system(auto["last_ckpt"]), load_system(keep["last_ckpt"])
    a, b = rebuilt.state_dict(), _blob(keep["last_ckpt"])["state_dict"]
    assert a.keys() == b.keys()
    worst = max(float((a[k].float() - b[k].float()).abs().max()) for k in a if a[k].is_floating_point())
    assert worst < 1e-5, f"resumed weights differ by up to {worst}"
    batch = _val_batch(cfg, rebuilt.tokenizer)
    pa = rebuilt.model.predict(batch["features"], generator=torch.Generator().manual_seed(3))
    pb = full.model.predict(batch["features"], generator=torch.Generator().manual_seed(3))
    assert torch.allclose(pa["trajectory"], pb["trajectory"], atol=1e-5)
    assert torch.allclose(pa["action_probs"], pb["action_probs"], atol=1e-6)
    model, _ = load_model_from_checkpoint(auto["last_ckpt"])  # the model alone (agent, lad-eval): encoder rebuilt too
    pc = model.predict(batch["features"], generator=torch.Generator().manual_seed(3))
    assert torch.equal(pa["trajectory"], pc["trajectory"]) and torch.equal(pa["action_probs"], pc["action_probs"])


def test_changed_or_missing_encoder_file_is_a_config_error(runs, tmp_path, capsys):
    from lad_drive.cli.evaluate import main as lad_eval
    from lad_drive.training.checkpoint import load_system

    root, encoder, results = runs
    ckpt = results["auto"][1]["last_ckpt"]
    backup = shutil.copy2(encoder, tmp_path / "original.pt")
    try:
        _save_encoder(results["auto"][0], encoder, seed=8)  # same architecture, other weights
        with pytest.raises(ConfigError, match=rf"{ENCODER_KEY}=.*encoder\.pt.* changed since the checkpoint"):
            load_system(ckpt)
        encoder.unlink()
        with pytest.raises(ConfigError, match=rf"{ENCODER_KEY}=.*encoder\.pt.*, which is missing"):
            load_system(ckpt)
        assert lad_eval(["openloop", "--ckpt", ckpt, "--out", str(tmp_path / "eval")]) == 2
        err = capsys.readouterr().err
        assert ENCODER_KEY in err and "missing" in err and "Traceback" not in err
    finally:
        shutil.copy2(backup, encoder)
    assert load_system(ckpt) is not None


def test_left_out_weights_can_be_pointed_at_a_copy_on_another_machine(runs, tmp_path):
    """``load_system(..., frozen_paths={config key: path})``: a copy with the same weights loads, others do not."""
    from lad_drive.training.checkpoint import load_system

    _, encoder, results = runs
    cfg, auto = results["auto"]
    copy = shutil.copy2(encoder, tmp_path / "copy.pt")
    system = load_system(auto["last_ckpt"], frozen_paths={ENCODER_KEY: str(copy)})
    assert system.hparams["frozen_sources"]["vision_encoder"]["path"] == str(copy)
    other = _save_encoder(cfg, tmp_path / "other.pt", seed=9)
    with pytest.raises(ConfigError, match=rf"{ENCODER_KEY}=.*other\.pt.* changed since the checkpoint"):
        load_system(auto["last_ckpt"], frozen_paths={ENCODER_KEY: str(other)})
    with pytest.raises(ConfigError, match=r"left out no frozen weights under model\.llm\.path"):
        load_system(auto["last_ckpt"], frozen_paths={"model.llm.path": str(tmp_path)})


def test_a_relative_encoder_path_is_found_from_the_checkpoint_upward(runs, tmp_path, monkeypatch):
    """A run records its encoder relative to where it ran (``data/embedded/encoder/encoder.pt`` in ``make train``);
    its checkpoints load from any working directory, the path looked up from the checkpoint's folder upward."""
    from lad_drive.models.trained import load_model_from_checkpoint
    from lad_drive.training.checkpoint import load_system

    root, encoder, results = runs
    cfg, auto = results["auto"]
    blob = _blob(auto["last_ckpt"])
    relative = str(encoder.relative_to(root))  # "encoder/encoder.pt"
    blob["hyper_parameters"]["frozen_sources"]["vision_encoder"]["path"] = relative
    blob["lad_frozen_weights"]["dropped"][0]["path"] = relative
    ckpt = root / "outputs_relative" / "run" / "checkpoints" / "last.ckpt"
    ckpt.parent.mkdir(parents=True)
    torch.save(blob, ckpt)
    monkeypatch.chdir(tmp_path)  # a folder where "encoder/encoder.pt" does not exist
    model, hparams = load_model_from_checkpoint(ckpt)
    assert hparams["frozen_sources"]["vision_encoder"]["path"] == str(encoder)
    assert load_system(ckpt).hparams["frozen_sources"]["vision_encoder"]["path"] == str(encoder)
    batch = _val_batch(cfg, load_system(auto["last_ckpt"]).tokenizer)
    want = load_model_from_checkpoint(auto["last_ckpt"])[0].predict(batch["features"],
                                                                     generator=torch.Generator().manual_seed(3))
    got = model.predict(batch["features"], generator=torch.Generator().manual_seed(3))
    assert torch.equal(want["trajectory"], got["trajectory"])
    elsewhere = tmp_path / "elsewhere" / "last.ckpt"  # nothing above this copy holds the file: the usual error
    elsewhere.parent.mkdir()
    shutil.copy2(ckpt, elsewhere)
    with pytest.raises(ConfigError, match=rf"{ENCODER_KEY}='encoder/encoder\.pt', which is missing"):
        load_model_from_checkpoint(elsewhere)


def test_resume_with_another_encoder_file_is_refused(runs, tmp_path, lad_roots):
    """``on_load_checkpoint`` (what ``trainer.fit(ckpt_path=...)`` calls before loading weights) checks the
    encoder the *current* config loads against the hash the checkpoint recorded."""
    root, encoder, results = runs
    lad_roots(root)
    cfg, first = results["first"]
    other = _save_encoder(cfg, tmp_path / "other.pt", seed=9)
    with pytest.raises(ConfigError, match=rf"{ENCODER_KEY}=.*other\.pt.* changed since the checkpoint"):
        _system(_config(root, other)).on_load_checkpoint(_blob(first["last_ckpt"]))
    same = _system(_config(root, encoder))
    blob = _blob(first["last_ckpt"])
    same.on_load_checkpoint(blob)
    same.load_state_dict(blob["state_dict"], strict=True)  # the left-out keys are back


def _system(cfg):
    from lad_drive.training.fit import build_system

    return build_system(cfg)


def _saved_keys(system) -> tuple[list[str], dict]:
    """What ``on_save_checkpoint`` (the hook Lightning calls when writing a checkpoint) leaves in the state dict."""
    checkpoint = {"state_dict": system.state_dict()}
    system.on_save_checkpoint(checkpoint)
    return list(checkpoint["state_dict"]), checkpoint["lad_frozen_weights"]


def test_random_frozen_parts_are_kept_under_auto_and_refused_by_drop(runs, lad_roots):
    root, encoder, _ = runs
    lad_roots(root)
    keys, record = _saved_keys(_system(_config(root, None)))
    assert record["dropped"] == [], "no weight file anywhere: a random frozen encoder and LLM must be kept"
    assert any(k.startswith("model.vision_encoder.") for k in keys) and any(k.startswith("model.llm.") for k in keys)
    for enc, names in ((None, "model.vision_encoder, model.llm"), (encoder, "model.llm")):
        with pytest.raises(ConfigError, match=f"frozen_weights=drop: frozen but randomly initialised.*: {names}; "):
            _system(_config(root, enc, "drop"))
    with pytest.raises(ConfigError, match=r"training.checkpoint.frozen_weights must be one of auto\|keep\|drop"):
        _system(_config(root, encoder, "sometimes"))


def test_drop_leaves_out_every_frozen_part_when_all_come_from_files(runs, lad_roots):
    """An LLM made trainable is not frozen, so ``drop`` only has the file-backed encoder to leave out."""
    root, encoder, _ = runs
    lad_roots(root)
    keys, record = _saved_keys(_system(_config(root, encoder, "drop", ["model.llm.frozen=false"])))
    assert [e["prefix"] for e in record["dropped"]] == ["model.vision_encoder"]
    assert not any(k.startswith("model.vision_encoder.") for k in keys) and any(k.startswith("model.llm.") for k in keys)


def test_a_pretrained_llm_folder_is_left_out_and_restored(runs, tmp_path, lad_roots):
    """The paper case in miniature: the frozen LLM comes from ``model.llm.path`` (a Hugging Face folder), so
    ``auto`` leaves ``model.llm.*`` out as well and a system built from the same folder fills it back in."""
    from safetensors.torch import save_file

    root, encoder, _ = runs
    lad_roots(root)
    random_llm = _system(_config(root, encoder)).model.llm
    folder = tmp_path / "llm"
    random_llm.config.save_pretrained(folder)
    save_file({f"model.{k}": v.contiguous() for k, v in random_llm.model.state_dict().items()},
              str(folder / "model.safetensors"))
    cfg = _config(root, encoder, extra=["model.llm.source=pretrained", f"model.llm.path={folder}"])
    keys, record = _saved_keys(_system(cfg))
    assert {e["config_key"]: e["prefix"] for e in record["dropped"]} == {
        ENCODER_KEY: "model.vision_encoder", "model.llm.path": "model.llm"}
    assert not any(k.startswith(("model.llm.", "model.vision_encoder.")) for k in keys)
    fresh = _system(cfg)  # rebuilt from the folder, as load_from_checkpoint would
    checkpoint = {"state_dict": {k: v for k, v in fresh.state_dict().items() if k in keys}, "lad_frozen_weights": record}
    fresh.on_load_checkpoint(checkpoint)
    fresh.load_state_dict(checkpoint["state_dict"], strict=True)
    assert torch.equal(fresh.model.llm.model.embed_tokens.weight, random_llm.model.embed_tokens.weight)
