"""What decides that a pipeline stage is up to date: a content fingerprint of its config and inputs
(lad_drive/fingerprints.py), never file times; and the config a stage uses is the one Hydra composed."""

from __future__ import annotations

import os

from omegaconf import OmegaConf

from lad_drive.config import compose, shard_urls
from lad_drive.fingerprints import clear_stamp, digest, is_current, read_stamp, stamp_path, write_stamp
from lad_drive.pipeline import STAGES, PipelineState

MICRO_DATA = ["experiment=tiny", "data.source=testgen", "data.generate.num_routes=3",
              "data.generate.testgen_image_size=[64,48]", "data.generate.testgen_lidar_points=200",
              "data.anchors.k=4", "data.anchors.n_init=1"]


def test_a_digest_is_of_the_content_not_of_its_key_order():
    assert digest({"a": 1, "b": [1, 2]}) == digest({"b": [1, 2], "a": 1})
    assert digest({"a": 1}) != digest({"a": 2}) and len(digest({})) == 16


def test_a_stamp_sits_beside_its_output_and_can_be_cleared(tmp_path):
    folder, file = tmp_path / "shards", tmp_path / "enc.pt"
    folder.mkdir()
    file.write_bytes(b"x")
    assert stamp_path(folder) == folder / ".fingerprint.json"
    assert stamp_path(file) == tmp_path / ".enc.pt.fingerprint.json"
    assert read_stamp(file) is None and not is_current(file, "abc")
    write_stamp(file, "abc", {"why": "test"})
    assert read_stamp(file) == "abc" and is_current(file, "abc") and not is_current(file, "abd")
    assert not is_current([file, tmp_path / "missing"], "abc"), "every output must exist"
    clear_stamp(file)
    assert read_stamp(file) is None


def _data_stage(overrides: list[str]) -> str:
    return STAGES["data"](compose(MICRO_DATA + overrides), PipelineState())


def test_the_data_stage_redoes_exactly_what_its_inputs_changed(lad_env):
    first = _data_stage([])
    assert "3 routes (testgen)" in first and "packed" in first and "k=4" in first
    for path in lad_env.rglob("*"):  # a copy or a checkout touches every file: nothing is redone for it
        os.utime(path)
    assert _data_stage([]) == "routes up to date; shards up to date; anchors up to date"
    # Another pack setting re-packs the same routes; the shards' bytes change, so the anchors are refitted.
    repacked = _data_stage(["data.pack.jpeg_quality=60"])
    assert repacked.startswith("routes up to date; packed") and repacked.endswith("k=4")
    # Another anchors setting refits the anchors only.
    assert _data_stage(["data.pack.jpeg_quality=60", "data.anchors.k=3"]) == \
        "routes up to date; shards up to date; k=3"
    # Other routes re-make everything downstream.
    assert _data_stage(["data.pack.jpeg_quality=60", "data.anchors.k=3", "data.generate.seed=5"]).startswith(
        "3 routes (testgen); packed")


def test_the_pack_stage_packs_with_the_config_hydra_composed():
    """``data.pack`` is conf/pack/default.yaml + the data set's delta + conf/labeling under ``labeling``: exactly
    what `lad-data pack --config NAME` loads, so a hand-run pack and the pipeline's agree, and a command-line
    override (``data.pack.cameras.front_crop=96``) reaches the packer."""
    from data_tools.packing import load_pack_config

    for data, name in (("embedded", "embedded"), ("lmdrive", "default")):
        cfg = compose(["experiment=tiny", f"data={data}"])
        assert OmegaConf.to_container(cfg.data.pack, resolve=True) == load_pack_config(name, {"seed": cfg.seed})
    cfg = compose(["experiment=tiny", "data.pack.cameras.front_crop=96"])
    assert OmegaConf.to_container(cfg.data.pack, resolve=True)["cameras"]["front_crop"] == 96


def test_shard_counts_are_written_once_in_the_pack_config():
    cfg = compose(["experiment=tiny"])
    assert cfg.data.train_urls == f"{cfg.data.shards_dir}/train-{{000000..000003}}.tar"
    assert cfg.data.val_urls == f"{cfg.data.shards_dir}/val-{{000000..000001}}.tar"
    more = compose(["experiment=tiny", "data.pack.shards.num_shards.train=6"])
    assert more.data.train_urls.endswith("train-{000000..000005}.tar")
    assert shard_urls("/s", "val", None) == "/s/val-*.tar", "null counts: every shard the pack wrote"
