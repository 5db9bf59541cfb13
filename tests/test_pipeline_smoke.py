"""`make train` at micro size: every stage of the embedded pipeline runs (generate → pack → anchors → encoder
pretraining → stage 1 → stage 2 → open-loop → closed-loop → summary), and a re-run skips what is up to date."""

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
    "training.curriculum.stages=[{name: spatial_grounding, start_epoch: 0, lambda_action: 0.0},"
    "{name: semantic_alignment, start_epoch: 1, lambda_action: 1.0}]",
    "training.figures.num_panels=1", "pipeline.openloop_max_batches=2", "pipeline.closed_loop_max_routes=1",
    "+agent.closed_loop.max_ticks=120",  # 6 s of driving: enough for a leaderboard record
]


def test_make_train_pipeline_end_to_end(lad_env, capsys):
    cfg = compose(MICRO)
    assert list(cfg.pipeline.stages) == ["data", "pretrain_encoder", "stage1", "stage2", "openloop", "closed_loop",
                                         "summary"]
    run_pipeline(cfg)
    out = capsys.readouterr().out
    run_dir = Path(cfg.paths.run_dir)
    data = lad_env / "data" / "embedded"
    assert (data / "shards" / "manifest.json").is_file() and (data / "anchors" / "anchors.npy").is_file()
    assert Path(cfg.pretrain.output).is_file()
    assert (run_dir / "checkpoints" / "last.ckpt").is_file() and (run_dir / "resolved_config.yaml").is_file()
    report = json.loads((run_dir / "eval" / "openloop" / "openloop.json").read_text())
    assert report["metrics"]["num_frames"] > 0
    closed = list((run_dir / "eval" / "closed_loop").glob("tiny_seed*.json"))
    assert closed and json.loads(closed[0].read_text())["_checkpoint"]["records"]
    for name in ("stage1", "stage2", "openloop", "closed_loop", "run folder", "dashboard"):
        assert name in out, f"summary table lacks {name!r}"

    # A re-run finds every output up to date and redoes nothing.
    run_pipeline(cfg)
    out = capsys.readouterr().out
    for phrase in ("routes up to date", "shards up to date", "anchors up to date", "'pretrain': 'up to date'",
                   "up to date (2 epochs)"):
        assert phrase in out, phrase


def test_data_stage_is_what_make_data_runs(lad_env):
    cfg = compose(["experiment=tiny", "pipeline.stages=[data]"])
    assert list(cfg.pipeline.stages) == ["data"] and "data" in STAGES


def test_unknown_stage_is_a_config_error(lad_env):
    with pytest.raises(ConfigError, match=r"unknown stage\(s\) \['trian'\]"):
        run_pipeline(compose(["experiment=tiny", "pipeline.stages=[trian]"]))
