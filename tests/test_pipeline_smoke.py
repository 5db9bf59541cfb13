"""`make train` at micro size: every stage of the embedded pipeline runs (generate → pack → anchors → encoder
pretraining → feature cache → stage 1 → stage 2 → one on-policy round → open-loop → intent → closed-loop → expert →
summary), its ``summary.json`` holds
the decisive numbers in the documented schema, and a re-run skips what is up to date."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lad_drive.config import compose
from lad_drive.errors import ConfigError
from lad_drive.pipeline import STAGES, run_pipeline

MICRO = [
    "experiment=tiny", "logger=csv", "data.source=testgen", "data.generate.num_routes=6",
    "data.generate.testgen_lidar_points=400", "data.max_frames=6", "data.features.lidar_max_points=256",
    "data.train_batches_per_epoch=2", "pretrain.epochs=1", "pretrain.train_batches_per_epoch=2",
    "trainer.max_epochs=2", "trainer.enable_progress_bar=false", "trainer.enable_model_summary=false",
    "trainer.check_val_every_n_epoch=1",
    "training.curriculum.stages=[{name: spatial_grounding, start_epoch: 0, lambda_action: 0.0},"
    "{name: semantic_alignment, start_epoch: 1, lambda_action: 1.0}]",
    "training.figures.num_panels=1", "pipeline.openloop_max_batches=2", "pipeline.closed_loop_max_routes=1",
    "pipeline.closed_loop_workers=1", "on_policy.rounds=1",
    "+agent.closed_loop.max_ticks=120",  # 6 s of driving: enough for a leaderboard record
]


def test_make_train_pipeline_end_to_end(lad_env, capsys):
    cfg = compose(MICRO)
    assert list(cfg.pipeline.stages) == ["data", "pretrain_encoder", "cache_features", "stage1", "stage2", "on_policy",
                                         "openloop", "intent", "closed_loop", "expert", "summary"]
    run_pipeline(cfg)
    out = capsys.readouterr().out
    run_dir = Path(cfg.paths.run_dir)
    data = lad_env / "data" / "embedded"
    assert (data / "shards" / "manifest.json").is_file() and (data / "anchors" / "anchors.npy").is_file()
    assert Path(cfg.pretrain.output).is_file()
    import torch

    encoder_metrics = torch.load(cfg.pretrain.output, weights_only=True)["metadata"]["metrics"]
    assert {"pretrain_val/occupancy_iou", "pretrain_val/junction_accuracy"} <= set(encoder_metrics), \
        "pretraining validates after its last epoch and keeps the metrics with the encoder"
    assert (run_dir / "checkpoints" / "last.ckpt").is_file() and (run_dir / "resolved_config.yaml").is_file()
    # the on_policy stage's round: the base routes (untouched) + the agent's drives, retrained; evaluated after it
    round1 = run_dir / "on_policy" / "round1"
    base_index = (data / "routes" / "dataset_index.txt").read_text().splitlines()
    round_index = (round1 / "routes" / "dataset_index.txt").read_text().splitlines()
    assert round_index[: len(base_index)] == base_index and len(round_index) > len(base_index)
    report = json.loads((run_dir / "eval" / "openloop" / "openloop.json").read_text())
    assert report["checkpoint"] == str(round1 / "run" / "checkpoints" / "last.ckpt")
    assert report["metrics"]["num_frames"] > 0
    closed = list((run_dir / "eval" / "closed_loop").glob("tiny_seed*.json"))
    assert closed and json.loads(closed[0].read_text())["_checkpoint"]["records"]
    for name in ("stage1", "stage2", "on_policy", "openloop", "intent", "closed_loop", "expert", "run folder", "dashboard",
                 "summary.json"):
        assert name in out, f"summary table lacks {name!r}"
    _check_summary_schema(json.loads((run_dir / "summary.json").read_text()), int(cfg.seed))

    # A re-run finds every output's fingerprint current and redoes nothing, even after every file was touched:
    # what decides is content (config, shard bytes, encoder and checkpoint bytes), not file times.
    import os

    for path in lad_env.rglob("*"):
        if path.is_file():
            os.utime(path)
    run_pipeline(cfg)
    out = capsys.readouterr().out
    for phrase in ("routes up to date", "shards up to date", "anchors up to date", "'pretrain_encoder': 'up to date'",
                   "'cache_features': 'up to date'", "up to date (2 epochs)", "'round1_routes': 'routes up to date'"):
        assert phrase in out, phrase
    from lad_drive.fingerprints import read_stamp

    seed = int(cfg.seed)
    for output in ("openloop/openloop.json", "intent.json", f"closed_loop/tiny_seed{seed}.json",
                   f"expert/tiny_seed{seed}.json"):
        assert read_stamp(run_dir / "eval" / output), f"{output} carries no fingerprint"
    report_again = json.loads((run_dir / "eval" / "openloop" / "openloop.json").read_text())
    assert report_again == report, "an up-to-date open-loop stage reads its report back, it does not recompute it"

    # A changed generation recipe re-makes the base routes, never a round's: the round's folder keeps its drives
    # (its data stage only packs what the round's collection made; it once re-generated the base over them).
    run_pipeline(compose(MICRO + ["data.generate.testgen_lidar_points=401"]))
    out = capsys.readouterr().out
    round_again = (round1 / "routes" / "dataset_index.txt").read_text().splitlines()
    assert round_again == round_index, "the round's aggregate lost its drives"
    assert "6 routes (testgen)" in out and "round routes" in out


def _check_summary_schema(summary: dict, seed: int) -> None:
    """The keys checks read (docs/training.md, "summary.json"): plain numbers, DS/RC in 0-100."""
    from lad_drive.constants import LATERAL_ACTIONS

    number = (int, float)
    openloop = summary["openloop"]
    for key in ("ade_m", "fde_m", "action_accuracy", "action_macro_recall", "ece"):
        assert isinstance(openloop[key], number) and not isinstance(openloop[key], bool), key
    assert set(openloop["action_recall"]) == set(LATERAL_ACTIONS)
    assert 0.0 <= openloop["action_accuracy"] <= 1.0
    for key in ("closed_loop", "expert"):
        block = summary[key]
        assert block["routes"] >= 1 and 0.0 <= block["DS"] <= 100.0 and 0.0 <= block["RC"] <= 100.0
        assert 0.0 <= block["IS"] <= 1.0
    assert summary["closed_loop"]["suite"] == "tiny"
    assert isinstance(summary["counterfactual_spread_m"], float)
    # null (not NaN: summary.json is strict JSON) when no validation frame qualifies, as in this micro data set
    flip = summary["instruction_flip_rate"]
    assert flip is None or 0.0 <= flip <= 1.0
    assert summary["seed"] == seed and "commit" in summary


def test_data_stage_is_what_make_data_runs(lad_env):
    cfg = compose(["experiment=tiny", "pipeline.stages=[data]"])
    assert list(cfg.pipeline.stages) == ["data"] and "data" in STAGES


def test_unknown_stage_is_a_config_error(lad_env):
    with pytest.raises(ConfigError, match=r"unknown stage\(s\) \['trian'\]"):
        run_pipeline(compose(["experiment=tiny", "pipeline.stages=[trian]"]))


def test_synth_overrides_reach_lad_data_as_dotted_keys():
    """``data.generate.synth_set`` may be nested (what ``+data.generate.synth_set.a.b=v`` builds on the command line)
    or hold dotted keys (a YAML file); both become ``lad-data synth --set a.b=v``."""
    from lad_drive.pipeline import _dotted

    nested = {"sensors": {"cameras": {"width": 320, "night_weathers": [14, 15]}}, "sensors.lidar.channels": 16}
    assert _dotted(nested) == {"sensors.cameras.width": 320, "sensors.cameras.night_weathers": [14, 15],
                               "sensors.lidar.channels": 16}
    cfg = compose(["experiment=tiny", "+data.generate.synth_set.recorder.preview_routes=0"])
    from omegaconf import OmegaConf

    assert _dotted(OmegaConf.to_container(cfg.data.generate.synth_set)) == {"recorder.preview_routes": 0}


def test_on_policy_rounds_need_the_embedded_world(lad_env):
    from lad_drive.pipeline import PipelineState

    cfg = compose(["experiment=tiny", "data.source=lmdrive"])
    with pytest.raises(ConfigError, match="on_policy"):
        STAGES["on_policy"](cfg, PipelineState())
    assert STAGES["on_policy"](compose(["experiment=tiny", "on_policy.rounds=0"]), PipelineState()).startswith("no rounds")


def test_a_round_retrains_from_scratch_in_its_own_folders(lad_env, tmp_path):
    """Each round trains stages 1-2 from scratch, with the recipe's epochs, on the aggregate routes, in its own
    data and run folders (a warm start or fewer epochs lose DS: docs/results.md §20)."""
    from lad_drive.pipeline import _round_config

    base = compose(["experiment=tiny"])
    sub = _round_config(base, tmp_path / "routes", tmp_path / "round1", "enc.pt")
    assert sub.data.source_dir == str(tmp_path / "routes") and sub.pretrain.output == "enc.pt"
    assert sub.paths.data_dir == str(tmp_path / "round1" / "data")
    assert sub.paths.run_dir == str(tmp_path / "round1" / "run")
    assert sub.trainer.max_epochs == base.trainer.max_epochs and sub.seed == base.seed
    assert sub.training.curriculum == base.training.curriculum


def test_new_drives_remove_the_checkpoints_a_round_trained_on_the_old_ones(lad_env, tmp_path, monkeypatch):
    """Training is up to date by epochs (it resumes last.ckpt): a round whose drives are re-collected (e.g. a
    changed base model drove them) drops its checkpoints, one whose drives are up to date keeps them to resume."""
    import lad_drive.eval.on_policy as on_policy
    from lad_drive.pipeline import PipelineState, _collect_round
    from lad_drive.sim.collect import DATASET_INDEX

    def drive(checkpoint, routes, *args, **kwargs):  # the embedded world's drives, stubbed: no routes
        routes.mkdir(parents=True)
        (routes / on_policy.ROUTES_FILE).write_text("[]")
        return []

    monkeypatch.setattr(on_policy, "training_routes", lambda *args: [])
    monkeypatch.setattr(on_policy, "collect_on_policy", drive)
    monkeypatch.setattr(on_policy, "describe_round", lambda results: "0 routes driven")
    model, base = tmp_path / "model.ckpt", tmp_path / "base"
    model.write_bytes(b"the checkpoint that drives")
    base.mkdir()
    (base / DATASET_INDEX).write_text("[]")
    stale = tmp_path / "round1" / "run" / "checkpoints" / "last.ckpt"

    def collect() -> str:  # what the round's drives did (the second value is their fingerprint)
        return _collect_round(compose(["experiment=tiny"]), PipelineState(last_ckpt=str(model)), base,
                              tmp_path / "round1" / "routes", 1000, stale.parent)[0]

    for _ in range(2):
        stale.parent.mkdir(parents=True, exist_ok=True)
        stale.write_bytes(b"trained on the old drives")
        assert collect() == "0 routes driven" and not stale.exists()
        stale.parent.mkdir(parents=True)
        stale.write_bytes(b"trained on these drives")
        assert collect() == "routes up to date" and stale.read_bytes() == b"trained on these drives"
        model.write_bytes(b"another checkpoint that drives")  # the next pass: new drives again
