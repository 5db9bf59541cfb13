"""Closed loop in the embedded world: run_suite writes a leaderboard-1.0 file that summarize reads back.

A random-initialised tiny model drives one route for a few ticks (a tick cap keeps the test fast; a capped route
is an unfinished one and scores as "Failed", as leaderboard 1.0 scores an interrupted route).
"""

from __future__ import annotations

import json

import pytest
import torch
from omegaconf import OmegaConf
from test_model_support import tiny_cfg

from lad_drive.agent.config import load_agent_config
from lad_drive.config import CONF_DIR
from lad_drive.eval.closed_loop import outcome_from_world_record, route_noise_seed, run_suite
from lad_drive.eval.leaderboard import INFRACTION_KEYS, read_results, route_record
from lad_drive.eval.summarize import summarize_files
from lad_drive.models import build_model


def test_world_record_becomes_a_scored_lb1_record():
    raw = {
        "route_id": "tiny_0_0003", "status": "Failed - Agent deviated from the route", "route_length": 120.0,
        "route_completion": 40.0, "duration_game": 12.5, "outside_route_lanes_pct": 20.0, "ticks": 125,
        "events": [{"key": "collisions_vehicle", "message": "Agent collided against object with type=vehicle"},
                   {"key": "route_dev", "message": "Agent deviated from the route at (x=1, y=2, z=0)"}],
        "infractions": {"outside_route_lanes": ["Agent went outside its route lanes for about 9.6 meters (20.00%)"]},
    }
    record = route_record(outcome_from_world_record(raw, index=3, duration_system=4.0, extra_meta={"noise_seed": 5}))
    assert record["status"] == "Failed - Agent deviated from the route"
    assert record["scores"]["score_route"] == 40.0
    assert record["scores"]["score_penalty"] == pytest.approx(0.6 * 0.8)  # vehicle x (1 - 20/100)
    assert record["scores"]["score_composed"] == pytest.approx(40.0 * 0.48)
    assert [len(record["infractions"][k]) for k in ("collisions_vehicle", "route_dev", "outside_route_lanes")] == [1] * 3
    assert record["meta"]["route_length"] == 120.0 and record["meta"]["noise_seed"] == 5
    still_running = dict(raw, status="Running", events=[], outside_route_lanes_pct=0.0)
    assert route_record(outcome_from_world_record(still_running, 0, 1.0))["status"] == "Failed"


def test_run_suite_writes_a_results_file_that_summarize_reads(tmp_path):
    torch.manual_seed(0)
    model = build_model(tiny_cfg())
    cfg = load_agent_config(overrides=["closed_loop.max_ticks=8", "controller.initial_brake_ticks=2",
                                       "inference.autocast_bf16=false", "closed_loop.bev_every=4"])
    cfg.preprocess.cameras = OmegaConf.load(CONF_DIR / "pack" / "embedded.yaml").cameras
    run_cfg = {"data": {"features": {"lidar_max_points": 256}}}
    out = tmp_path / "tiny_seed3.json"
    document = run_suite(model, suite="tiny", seed=3, out_path=out, cfg={"agent": cfg}, run_cfg=run_cfg,
                         max_routes=1, gif=True, progress=False)

    on_disk = json.loads(out.read_text())
    assert on_disk == json.loads(json.dumps(document))
    assert on_disk["_checkpoint"]["progress"] == [1, 1] and len(on_disk["labels"]) == 12
    record = on_disk["_checkpoint"]["records"][0]
    assert set(record["infractions"]) == set(INFRACTION_KEYS)
    assert record["meta"]["noise_seed"] == route_noise_seed(3, record["route_id"])
    assert on_disk["lad_drive"]["noise_seeds"] == {record["route_id"]: record["meta"]["noise_seed"]}
    assert record["meta"]["ticks"] == 8 and record["status"].startswith("Failed")
    assert (tmp_path / "tiny_seed3_bev" / f"{record['route_id']}.gif").stat().st_size > 0

    assert not read_results(out).partial
    summary = summarize_files([str(out)])
    assert summary["table"]["tiny"]["DS"] == pytest.approx(record["scores"]["score_composed"])


@pytest.fixture
def checkpoint(tmp_path):
    """A checkpoint as `lad-train` writes it (weights + hyper-parameters incl. the resolved run config)."""
    import lightning.pytorch as pl

    from lad_drive.training.system import LADDriveSystem

    torch.manual_seed(0)
    model_cfg = OmegaConf.to_container(tiny_cfg(), resolve=False)
    model_cfg["llm"]["path"] = None
    cameras = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "pack" / "embedded.yaml").cameras)
    run_config = {"model": {"name": model_cfg["name"]},
                  "data": {"max_frames": 40, "pack": {"cameras": cameras},
                           "features": {"max_frames": 40, "lidar_max_points": 256, "seed": 0}}}
    system = LADDriveSystem(model_cfg, {"lr": 1e-4}, run_config=run_config)
    path = tmp_path / "tiny.ckpt"
    torch.save({"state_dict": system.state_dict(), "hyper_parameters": dict(system.hparams),
                "pytorch-lightning_version": pl.__version__}, path)
    return path


def test_cli_closed_loop_from_a_checkpoint(checkpoint, tmp_path, capsys):
    from lad_drive.cli.evaluate import main as lad_eval

    out = tmp_path / "tiny_cli.json"
    code = lad_eval(["closed-loop", "--ckpt", str(checkpoint), "--suite", "tiny", "--out", str(out),
                     "--max-routes", "1", "closed_loop.max_ticks=4", "inference.autocast_bf16=false"])
    assert code == 0
    assert "DS" in capsys.readouterr().out
    meta = read_results(out).records[0]["meta"]
    assert meta["ticks"] == 4 and "safety_brake_ticks" not in meta  # the default results file is unchanged
    guarded = tmp_path / "tiny_cli_guarded.json"
    assert lad_eval(["closed-loop", "--ckpt", str(checkpoint), "--suite", "tiny", "--out", str(guarded),
                     "--max-routes", "1", "closed_loop.max_ticks=4", "inference.autocast_bf16=false",
                     "safety_brake.enabled=true", "kerb_avoidance.enabled=true"]) == 0
    meta = read_results(guarded).records[0]["meta"]
    assert 0 <= meta["safety_brake_ticks"] <= 4 and 0 <= meta["kerb_avoided_ticks"] <= 4  # how often each acted


def test_cli_refuses_a_checkpoint_that_does_not_match_the_agent(checkpoint, tmp_path, capsys):
    from lad_drive.cli.evaluate import main as lad_eval

    code = lad_eval(["closed-loop", "--ckpt", str(checkpoint), "--out", str(tmp_path / "x.json"),
                     "buffer.max_frames=80"])
    err = capsys.readouterr().err
    assert code == 2 and "agent.buffer.max_frames=80 exceeds" in err and "Traceback" not in err
    code = lad_eval(["closed-loop", "--ckpt", str(checkpoint), "--out", str(tmp_path / "y.json"), "--workers", "2",
                     "--max-routes", "2", "buffer.max_frames=80"])
    err = capsys.readouterr().err  # the workers' error reaches the user, not a broken process pool
    assert code == 2 and "agent.buffer.max_frames=80 exceeds" in err and "Traceback" not in err
    assert lad_eval(["closed-loop", "--ckpt", str(tmp_path / "missing.ckpt")]) == 2


def _without_wall_times(document: dict) -> dict:
    """A results document with its wall-clock fields removed (the only thing two runs of a route differ in)."""
    text = json.dumps(document)
    doc = json.loads(text)
    for record in doc["_checkpoint"]["records"]:
        record["meta"].pop("duration_system", None)
    doc["_checkpoint"]["global_record"]["meta"].pop("duration_system", None)
    return doc


def test_route_parts_merge_into_the_single_run_file(tmp_path, capsys):
    """``--part i/n`` drives routes k with k % n == i (one SLURM array task); ``lad-eval merge-parts`` joins the
    parts into the file one run writes: the same records in suite order, scores, progress and noise seeds."""
    from lad_drive.cli.evaluate import main as lad_eval
    from lad_drive.errors import ConfigError

    torch.manual_seed(0)
    model = build_model(tiny_cfg())
    cfg = load_agent_config(overrides=["closed_loop.max_ticks=6", "controller.initial_brake_ticks=2"])
    cfg.preprocess.cameras = OmegaConf.load(CONF_DIR / "pack" / "embedded.yaml").cameras
    common = dict(suite="tiny", seed=3, cfg={"agent": cfg}, run_cfg={"data": {"features": {"lidar_max_points": 256}}},
                  max_routes=3, progress=False)
    single = run_suite(model, out_path=tmp_path / "tiny_seed3.json", **common)
    parts = [tmp_path / f"part{i}.json" for i in range(2)]
    for i, path in enumerate(parts):
        document = run_suite(model, out_path=path, part=(i, 2), **common)
        assert document["lad_drive"]["route_indices"] == [k for k in range(3) if k % 2 == i]
        assert not read_results(path).partial, "a part is complete on its own routes"
    assert lad_eval(["merge-parts", str(parts[1]), str(parts[0]), "--out", str(tmp_path / "merged.json")]) == 0
    merged = json.loads((tmp_path / "merged.json").read_text())
    assert _without_wall_times(merged) == _without_wall_times(single)
    assert "3 routes" in capsys.readouterr().out

    assert lad_eval(["merge-parts", str(parts[0]), "--out", str(tmp_path / "short.json")]) == 2  # a part missing
    assert "parts 0..1 of 2" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="has no route"):
        run_suite(model, out_path=tmp_path / "none.json", part=(5, 6), **common)
