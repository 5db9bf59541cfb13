"""Products of a packed shard set: k-means anchors + normalisation box, verification, statistics."""

from __future__ import annotations

import io
import json
import shutil
import tarfile

import numpy as np
import pytest

from data_tools.anchors import fit_anchors
from data_tools.cli import main as lad_data
from data_tools.packing import load_pack_config, pack_dataset
from data_tools.statistics import compute_stats
from data_tools.testgen import generate_routes
from data_tools.verification import verify_shards
from lad_drive.errors import ConfigError
from lad_drive.models.anchors import load_anchors


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    root = tmp_path_factory.mktemp("routes")
    generate_routes(root, 6, seed=11, image_size=(48, 36), lidar_points=80)
    out = tmp_path_factory.mktemp("shards")
    cfg = load_pack_config("embedded", {"shards": {"num_shards": {"train": 2, "val": 1}}})
    pack_dataset(root, out, cfg, progress=False)
    return out


def test_anchors_cover_the_futures_and_fit_inside_the_box(shards, tmp_path):
    urls = sorted(str(p) for p in shards.glob("*.tar"))
    stats = fit_anchors(urls, k=5, seed=0, out_dir=tmp_path, n_init=2)
    anchors, saved = load_anchors(tmp_path)
    assert anchors.shape == (5, 5, 2) and anchors.dtype == np.float32
    low, high = np.array(saved["normalisation"]["low"]), np.array(saved["normalisation"]["high"])
    assert ((anchors.reshape(-1, 2) >= low) & (anchors.reshape(-1, 2) <= high)).all()
    assert saved["all_anchors_inside"] and saved["k"] == 5 and saved["seed"] == 0 and saved["margin"] == 1.0
    assert saved["num_trajectories"] == sum(saved["cluster_sizes"]) == stats["num_trajectories"]
    # Ego frame: at 6 m/s every anchor ends about 15 m ahead (x forward), never behind.
    assert (anchors[:, -1, 0] > 8).all() and np.allclose(anchors[:, 0, 0], 3.0, atol=0.3)
    assert (tmp_path / "anchors.png").stat().st_size > 5000
    again = fit_anchors(urls, k=5, seed=0, n_init=2)
    np.testing.assert_array_equal(again["anchors"], anchors)  # seeded


def test_anchors_cli_uses_the_train_split_and_rejects_a_too_large_k(shards, tmp_path, capsys):
    assert lad_data(["anchors", str(shards), "--k", "4", "--out", str(tmp_path / "a")]) == 0
    stats = json.loads((tmp_path / "a" / "anchor_stats.json").read_text())
    assert stats["k"] == 4 and set(stats["normalisation"]) == {"low", "high"}
    assert lad_data(["anchors", str(shards), "--k", "100000", "--out", str(tmp_path / "b")]) == 2
    assert "needs at least" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="not found"):
        load_anchors(tmp_path / "b")


def test_verify_accepts_a_fresh_pack(shards):
    report = verify_shards(shards, min_shards=1)
    assert report["ok"], report["problems"]
    assert report["samples"] == json.loads((shards / "manifest.json").read_text())["written_clips"]


def test_verify_catches_tampering_and_too_few_shards(shards, tmp_path, capsys):
    copy = tmp_path / "copy"
    shutil.copytree(shards, copy)
    assert not verify_shards(copy, min_shards=8)["ok"]  # 2 train shards < 8 readers
    victim = copy / "train-000000.tar"
    with tarfile.open(victim) as tar:  # drop one sample's waypoints: count, checksum and decode all fail
        members = [(m, tar.extractfile(m).read()) for m in tar.getmembers()]
    first_key = members[0][0].name.split(".")[0]
    with tarfile.open(victim, "w") as tar:
        for m, data in members:
            if not (m.name.startswith(first_key) and m.name.endswith("waypoints.npy")):
                tar.addfile(m, io.BytesIO(data))
    report = verify_shards(copy)
    assert not report["ok"]
    text = "\n".join(report["problems"])
    assert "sha256" in text and "waypoints.npy" in text
    assert lad_data(["verify", str(copy)]) == 1
    assert "FAIL" in capsys.readouterr().out


def test_stats_count_clips_and_frames(shards, tmp_path):
    manifest = json.loads((shards / "manifest.json").read_text())
    stats = compute_stats(sorted(str(p) for p in shards.glob("*.tar")))
    assert stats["clips"] == manifest["written_clips"]
    assert sum(stats["lateral"].values()) == stats["frames"] == sum(s["frames"] for s in manifest["shards"])
    assert set(stats["family"]) <= {"Turn", "Follow", "Notice", "Other"}
    assert sum(stats["split"].values()) == stats["clips"]
    assert lad_data(["stats", str(shards), "--out", str(tmp_path)]) == 0
    assert (tmp_path / "stats.png").stat().st_size > 5000
    assert json.loads((tmp_path / "stats.json").read_text())["clips"] == stats["clips"]
