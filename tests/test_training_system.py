"""The Lightning system end to end at micro size: a fit writes checkpoints that load with nothing else, a resume
from last.ckpt reproduces the uninterrupted run, the curriculum switches λ_action at its boundary, and the
feature cache trains without the encoder but refuses a cache made with other encoder weights."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf, open_dict
from test_training_datamodule import write_split

from lad_drive.config import compose
from lad_drive.errors import ConfigError


def write_anchors(folder: Path) -> None:
    """Nine constant-speed arcs and a normalisation box containing them (contract C3 files)."""
    folder.mkdir(parents=True, exist_ok=True)
    t = np.arange(1, 6) * 0.5
    anchors = np.stack([np.stack([v * t, c * (v * t) ** 2], -1) for v in (1, 2, 4) for c in (-0.05, 0, 0.05)])
    np.save(folder / "anchors.npy", anchors.astype(np.float32))
    (folder / "anchor_stats.json").write_text(json.dumps({"normalisation": {"low": [-2, -6], "high": [14, 6]}, "k": 9}))


def micro_config(root: Path, extra: list[str] | None = None, experiment: str = "tiny"):
    """The tiny experiment shrunk to seconds: 2 train batches per epoch, micro images, CSV logging only."""
    shards = root / "data" / "embedded" / "shards"
    if not (shards / "manifest.json").exists():
        write_split(shards, "train", 4, 2)
        write_split(shards, "val", 2, 1)
        write_anchors(root / "data" / "embedded" / "anchors")
    cfg = compose([
        f"experiment={experiment}", "logger=csv", "trainer.enable_progress_bar=false", "trainer.enable_model_summary=false",
        "trainer.max_epochs=2", "data.batch_size=2", "data.train_batches_per_epoch=2", "data.features.lidar_max_points=256",
        "trainer.precision=32-true", "trainer.log_every_n_steps=1", "training.figures.num_panels=1",
        "trainer.check_val_every_n_epoch=1",
        "training.curriculum.stages=[{name: s1, start_epoch: 0, lambda_action: 0.0},"
        "{name: s2, start_epoch: 1, lambda_action: 1.0}]",
        *(extra or []),
    ])
    OmegaConf.resolve(cfg)  # pin the env-derived paths now (the fixture restores the environment afterwards)
    return cfg


def _fit(cfg, **kw):
    from lad_drive.training.fit import fit

    return fit(cfg, **kw)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """One 2-epoch micro run shared by the checkpoint tests (module scope keeps the suite fast)."""
    import os

    root = tmp_path_factory.mktemp("run")
    env = {"LAD_ROOT": str(root), "LAD_DATA_DIR": str(root / "data"), "LAD_OUTPUT_DIR": str(root / "outputs")}
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        cfg = micro_config(root)
        result = _fit(cfg)
    finally:
        for k, v in old.items():
            os.environ.pop(k) if v is None else os.environ.__setitem__(k, v)
    return root, cfg, result


def test_fit_logs_losses_stage_lr_and_metrics(trained):
    root, cfg, result = trained
    assert result["epochs"] == 2 and result["global_step"] == 4
    rows = list(csv.DictReader(open(Path(cfg.paths.run_dir) / "csv" / "metrics.csv")))
    columns = set(rows[0])
    for name in ("train/loss_step", "train/loss_epoch", "train/loss_wp_step", "train/loss_cls_step",
                 "train/loss_action_step", "curriculum/stage",
                 "curriculum/lambda_action", "val/loss", "val/ade", "val/fde", "val/min_ade", "val/action_accuracy",
                 "val/recall_LEFT", "val/l2_2.5s", "val/ece"):
        assert name in columns, name
    assert any(c.startswith("lr-AdamW") for c in columns)
    lambdas = [(int(r["epoch"]), float(r["curriculum/lambda_action"])) for r in rows if r.get("curriculum/lambda_action")]
    assert sorted(set(lambdas)) == [(0, 0.0), (1, 1.0)], "stage 1 (λ 0) in epoch 0, stage 2 (λ 1) from epoch 1"
    action = [float(r["train/loss_action_step"]) for r in rows if r.get("train/loss_action_step")]
    assert action[0] == 0.0 and action[-1] > 0.0
    plots = {p.name.split("_step")[0] for p in (Path(cfg.paths.run_dir) / "plots").glob("*.png")}
    assert {"anchors", "val_confusion_matrix", "val_reliability", "val_qualitative_0"} <= plots


def test_checkpoint_carries_everything_needed(trained):
    from lad_drive.models.trained import load_model_from_checkpoint

    root, cfg, result = trained
    blob = torch.load(result["last_ckpt"], map_location="cpu", weights_only=True)  # no pickled code
    hp = blob["hyper_parameters"]
    assert np.asarray(hp["anchors"]).shape == (9, 5, 2) and hp["anchor_stats"]["normalisation"]["low"] == [-2, -6]
    assert hp["tokenizer"]["kind"] == "word" and hp["run_config"]["experiment_name"] == "tiny"
    model, hparams = load_model_from_checkpoint(result["last_ckpt"])
    assert not model.training and hparams["run_config"]["data"]["batch_size"] == 2
    assert torch.equal(model.anchors, torch.tensor(hp["anchors"]))


def test_checkpoint_predicts_like_the_trained_system(trained, monkeypatch):
    from lad_drive.data.datamodule import ClipDataModule
    from lad_drive.models.trained import load_model_from_checkpoint
    from lad_drive.training.checkpoint import load_system

    root, cfg, result = trained
    system = load_system(result["last_ckpt"])
    dm = ClipDataModule(cfg.data, system.tokenizer, seed=0)
    dm.setup("validate")
    batch = next(iter(dm.val_dataloader()))
    a = system.model.predict(batch["features"], generator=torch.Generator().manual_seed(3))
    b = load_system(result["last_ckpt"]).model.predict(batch["features"], generator=torch.Generator().manual_seed(3))
    model, _ = load_model_from_checkpoint(result["last_ckpt"])  # the model alone, as the agent and lad-eval load it
    c = model.predict(batch["features"], generator=torch.Generator().manual_seed(3))
    assert a["trajectory"].shape == (2, batch["features"]["frame_mask"].shape[1], 5, 2)
    for other in (b, c):
        assert torch.equal(a["trajectory"], other["trajectory"]) and torch.equal(a["action_probs"], other["action_probs"])


def test_openloop_report_from_the_checkpoint_alone(trained, tmp_path):
    from lad_drive.eval.openloop import evaluate_checkpoint

    root, cfg, result = trained
    report = evaluate_checkpoint(result["last_ckpt"], out_dir=tmp_path, progress=False, num_panels=1)
    m = report["metrics"]
    assert m["num_frames"] > 0 and set(m["l2"]) == {"0.5s", "1.0s", "1.5s", "2.0s", "2.5s"}
    assert m["min_ade"] <= m["ade"] + 1e-9 and 0.0 <= m["ece"] <= 1.0
    assert np.asarray(m["confusion"]).sum() == m["num_frames"]
    saved = json.loads((tmp_path / "openloop.json").read_text())
    assert saved["metrics"]["ade"] == pytest.approx(m["ade"])
    assert "| L2 0.5s |" in (tmp_path / "openloop.md").read_text()
    assert (tmp_path / "reliability.png").stat().st_size > 0 and (tmp_path / "panel_0.png").exists()


def test_resume_from_last_ckpt_reproduces_the_uninterrupted_run(trained, tmp_path, lad_roots):
    """Epoch 0, then resume for epoch 1 == the 2-epoch run: same weights (same batches, RNG, LR and stage)."""
    root, cfg_full, full = trained
    lad_roots(root, tmp_path / "outputs")
    cfg = micro_config(root)
    first = _fit(cfg, max_epochs=1)
    assert first["epochs"] == 1
    resumed = _fit(cfg, max_epochs=2, ckpt_path=first["last_ckpt"])
    assert resumed["global_step"] == full["global_step"]
    a = torch.load(full["last_ckpt"], map_location="cpu", weights_only=True)["state_dict"]
    b = torch.load(resumed["last_ckpt"], map_location="cpu", weights_only=True)["state_dict"]
    assert a.keys() == b.keys()
    worst = max(float((a[k].float() - b[k].float()).abs().max()) for k in a if a[k].is_floating_point())
    assert worst < 1e-5, f"resumed weights differ by up to {worst}"


def _with_saved_encoder(root, tmp_path, overrides=()):
    """The micro config with a freshly initialised (seed 0) encoder saved to a file and named as the frozen
    encoder, one epoch: what the feature-cache tests build a cache from."""
    from lad_drive.models.vision import build_vision_encoder
    from lad_drive.training.pretrain_encoder import save_encoder

    torch.manual_seed(0)
    encoder = build_vision_encoder(micro_config(root).model.vision_encoder)
    encoder_path = save_encoder(encoder, tmp_path / "enc.pt", {})
    return micro_config(root, [f"model.vision_encoder.checkpoint={encoder_path}", "trainer.max_epochs=1",
                               *overrides])


def test_feature_cache_trains_without_the_encoder_and_checks_its_hash(trained, tmp_path, lad_roots):
    from lad_drive.data.feature_cache import read_cache_manifest
    from lad_drive.training.feature_cache import build_feature_cache

    root, _, _ = trained
    lad_roots(root, tmp_path / "outputs")
    cfg = _with_saved_encoder(root, tmp_path)
    cache = tmp_path / "features"
    build_feature_cache(cfg, cache, progress=False)
    manifest = read_cache_manifest(cache)
    assert sum(s["count"] for s in manifest["shards"]) == 8 + 2
    # The tokens replace cameras and LiDAR; the per-frame actors (pretraining targets) are left out: nothing reads them.
    kinds = {name.rsplit(".", 2)[-2].split("_")[0] for name in _cached_members(cache)}
    assert {"vision", "waypoints", "meta"} <= kinds and not kinds & {"rgb", "lidar", "actors"}, kinds
    with open_dict(cfg):
        cfg.data.features_dir = str(cache)
    result = _fit(cfg)
    assert result["global_step"] == 2 and np.isfinite(result["metrics"]["val/loss"])
    saved = torch.load(result["last_ckpt"], map_location="cpu", weights_only=True)["hyper_parameters"]
    # The saved model config never names the encoder file; under frozen_weights=auto the file is recorded in
    # frozen_sources instead and the checkpoint is rebuilt from it (tests/test_train_checkpoint_frozen.py).
    assert saved["model_cfg"]["vision_encoder"]["checkpoint"] is None
    assert saved["frozen_sources"]["vision_encoder"]["path"] == str(cfg.model.vision_encoder.checkpoint)
    # Another encoder (here: a freshly initialised one, no checkpoint) must be refused.
    with open_dict(cfg):
        cfg.model.vision_encoder.checkpoint = None
    torch.manual_seed(123)
    with pytest.raises(ConfigError, match="re-run `lad-data cache-features`"):
        _fit(cfg)




def _cached_members(cache: Path) -> dict[str, bytes]:
    import tarfile

    members = {}
    for shard in sorted(cache.glob("*.tar")):
        with tarfile.open(shard) as tar:
            members.update({m.name: tar.extractfile(m).read() for m in tar.getmembers() if m.isfile()})
    return members


def test_a_new_cache_reuses_the_tokens_of_clips_an_earlier_cache_holds(trained, tmp_path, lad_roots, monkeypatch):
    """The DAgger rounds re-cache the base clips among their new ones: a clip whose sensors digest an earlier cache
    of the same encoder holds keeps its tokens (byte for byte what the encoder gives) instead of being encoded
    again; another encoder's cache is not reused."""
    import lad_drive.training.feature_cache as fc

    root, _, _ = trained
    lad_roots(root, tmp_path / "outputs")
    cfg = _with_saved_encoder(root, tmp_path)
    calls = []
    encode = fc.encode_features
    monkeypatch.setattr(fc, "encode_features", lambda *a: calls.append(1) or encode(*a))
    fc.build_feature_cache(cfg, tmp_path / "first", progress=False)
    encodings, calls[:] = len(calls), []  # each clip, and each train clip's yaw-rotated views
    fc.build_feature_cache(cfg, tmp_path / "again", progress=False, reuse_from=tmp_path / "first")
    assert encodings > 8 + 2 and calls == []  # every clip reused
    first, again = _cached_members(tmp_path / "first"), _cached_members(tmp_path / "again")
    assert first == again and any(name.endswith(fc.SENSORS_DIGEST_MEMBER) for name in first)
    with open_dict(cfg):
        cfg.model.vision_encoder.checkpoint = None  # other weights: nothing to reuse
    torch.manual_seed(5)
    fc.build_feature_cache(cfg, tmp_path / "other", progress=False, reuse_from=tmp_path / "first")
    assert len(calls) == encodings
def test_clis_turn_bad_input_into_one_line_errors(lad_env, capsys):
    """`lad-eval openloop` and `lad-data cache-features` exit 2 with a one-line message, no traceback."""
    from data_tools.cli import main as lad_data
    from lad_drive.cli.evaluate import main as lad_eval

    assert lad_eval(["openloop", "--ckpt", str(lad_env / "missing.ckpt")]) == 2
    err = capsys.readouterr().err
    assert "missing.ckpt" in err and "not found" in err and "Traceback" not in err
    assert lad_data(["cache-features", str(lad_env / "features"), "experiment=tiny"]) == 2
    err = capsys.readouterr().err
    # The embedded default rotates training windows, so the missing shards show first as a missing manifest.
    assert "no manifest in data.shards_dir" in err and "Traceback" not in err


def test_yaw_augmentation_caches_the_rotated_tokens_and_trains_on_them(trained, tmp_path, lad_roots):
    """With ``augment.yaw.probability`` > 0 the cache also stores the encoder's tokens of the sensors turned by
    every offset ([K, T, N, C], train shards only: validation never rotates), equal to encoding the rotated clip; the
    manifest names the offsets, and a fit on that cache runs."""
    import math

    import webdataset as wds

    from lad_drive.data.feature_cache import decode_feature_clip, read_cache_manifest
    from lad_drive.data.features import ClipFeatureBuilder
    from lad_drive.data.reader import decode_clip
    from lad_drive.data.sensors import CameraSizes
    from lad_drive.data.shards import ShardManifest
    from lad_drive.data.yaw_rotation import YAW_TOKENS, rotate_clip, view_focal_lengths
    from lad_drive.models.checkpoints import build_encoder
    from lad_drive.models.tokenizer import build_tokenizer
    from lad_drive.training.feature_cache import ALL_FRAMES, EncoderOnly, build_feature_cache, encode_clip_tokens

    root, _, _ = trained
    lad_roots(root, tmp_path / "outputs")
    cfg = micro_config(root)
    shards = Path(str(cfg.data.shards_dir))
    manifest = ShardManifest.load(shards)
    sizes = {"front_resize": [64, 48], "front_crop": 48, "side_resize": [48, 36], "side_crop": 32,
             "center_fraction": 0.25, "center_size": 32}
    manifest.config = {**manifest.config, "cameras": sizes}  # what `lad-data pack` records; the rotation needs it
    manifest.save(shards)
    cfg = _with_saved_encoder(root, tmp_path, ["data.features.augment.yaw.probability=0.5",
                                               "data.features.augment.yaw.offsets_deg=[-6.0,6.0]"])
    cache = tmp_path / "features"
    build_feature_cache(cfg, cache, progress=False)
    written = read_cache_manifest(cache)
    assert written["yaw_offsets_deg"] == [-6.0, 6.0]
    train_entry = next(e for e in written["shards"] if e["split"] == "train")
    val_entry = next(e for e in written["shards"] if e["split"] == "val")
    raw = next(iter(wds.WebDataset([str(cache / train_entry["name"])], shardshuffle=False, empty_check=False)))
    cached = decode_feature_clip(raw)
    assert cached[YAW_TOKENS].shape == (2, *cached["vision_tokens"].shape)
    source = next(iter(wds.WebDataset([train_entry["source"]], shardshuffle=False, empty_check=False)))
    builder = ClipFeatureBuilder(OmegaConf.merge(cfg.data.features, {"max_frames": ALL_FRAMES}),
                                 build_tokenizer(cfg.model.tokenizer, cfg.model.llm))
    model = EncoderOnly(build_encoder(cfg.model), 64)
    focal = view_focal_lengths(CameraSizes.from_config(sizes), 100.0)
    expected = encode_clip_tokens(model, builder, rotate_clip(decode_clip(source), math.radians(6.0), focal))
    np.testing.assert_allclose(cached[YAW_TOKENS][1].astype(np.float32), expected, atol=2e-2, rtol=1e-2)
    assert not np.allclose(cached[YAW_TOKENS][1], cached["vision_tokens"])
    val_raw = next(iter(wds.WebDataset([str(cache / val_entry["name"])], shardshuffle=False, empty_check=False)))
    assert YAW_TOKENS not in decode_feature_clip(val_raw)
    with open_dict(cfg):
        cfg.data.features_dir = str(cache)
    result = _fit(cfg)
    assert result["global_step"] == 2 and np.isfinite(result["metrics"]["val/loss"])
