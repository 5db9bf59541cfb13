"""Re-packing after the source changed: exactly the shards made from the changed input are rebuilt.

A shard is resumed only when its clip plan (navigation entries and what derives from them) and the size and
mtime of every source file it read are unchanged; otherwise it is re-packed and the manifest says why.
"""

from __future__ import annotations

import json
import shutil

import pytest

from data_tools.clips import sample_key
from data_tools.packing import load_pack_config, pack_dataset
from data_tools.testgen import generate_routes
from data_tools.verification import verify_shards
from lad_drive.data import read_clips

NAVIGATION = "navigation_instruction_list.txt"
SMALL = {
    "cameras": {"front_resize": [43, 32], "front_crop": 32, "side_resize": [22, 16], "side_crop": 16,
                "center_size": 16},
    "shards": {"clips_per_shard": 2, "num_shards": {"train": None, "val": None}},
}


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    root = tmp_path_factory.mktemp("routes")
    generate_routes(root, 4, seed=11, image_size=(48, 36), lidar_points=60)
    return root


@pytest.fixture
def src(generated, tmp_path):
    """A private copy of the generated dataset, free to be edited."""
    copy = tmp_path / "src"
    shutil.copytree(generated, copy)
    return copy


def pack(src, out, **overrides):
    return pack_dataset(src, out, load_pack_config("default", {**SMALL, **overrides}), progress=False)


def clips_by_shard(out) -> dict[str, dict[str, dict]]:
    """Shard name -> sample key -> clip (JPEGs left encoded)."""
    return {p.name: {c["key"]: c for c in read_clips(str(p), decode=False)} for p in sorted(out.glob("*.tar"))}


def shard_of(shards: dict, key: str) -> str:
    return next(name for name, clips in shards.items() if key in clips)


def edit_navigation(src, edit) -> None:
    path = src / NAVIGATION
    entries = [json.loads(line) for line in path.read_text().splitlines()]
    entries = edit(entries)
    path.write_text("".join(json.dumps(e) + "\n" for e in entries))


def assert_consistent(out, manifest) -> None:
    report = verify_shards(out, decode=False)
    assert report["ok"], report["problems"]
    assert manifest["written_clips"] + manifest["skipped_clips"] == manifest["source_clips"]


def test_an_edited_navigation_line_repacks_only_its_shard(src, tmp_path):
    out = tmp_path / "out"
    first = pack(src, out)
    before = clips_by_shard(out)
    line0 = json.loads((src / NAVIGATION).read_text().splitlines()[0])
    key = sample_key(line0["route_path"], 0)  # the route's first clip is line 0
    assert before[shard_of(before, key)][key]["instruction_id"] == 38

    def to_highway(entries):  # same line count, same family: only the instruction of line 0 changes
        entries[0].update(instruction_id=39, instruction="Follow-02-s2")
        return entries

    edit_navigation(src, to_highway)
    second = pack(src, out)
    after = clips_by_shard(out)
    assert after[shard_of(after, key)][key]["instruction_id"] == 39
    assert second["run"]["resumed_shards"] == len(first["shards"]) - 1
    assert [r["name"] for r in second["run"]["repacked_shards"]] == [shard_of(before, key)]
    assert "clip plan" in second["run"]["repacked_shards"][0]["changed"]
    assert_consistent(out, second)


def test_a_corrupted_source_jpeg_is_noticed(src, tmp_path):
    out = tmp_path / "out"
    first = pack(src, out)
    before = clips_by_shard(out)
    name, key = next((n, k) for n, clips in before.items() for k in clips if k.endswith("_c0001"))
    clip = before[name][key]
    # The last frame of a route's second clip is used by no other clip (the first clip ends before it starts).
    jpeg = src / clip["route"] / "rgb_full" / f"{clip['frame_ids'][-1]:04d}.jpg"
    jpeg.write_bytes(jpeg.read_bytes()[: jpeg.stat().st_size // 2])
    second = pack(src, out)
    assert second["run"]["resumed_shards"] == len(first["shards"]) - 1
    assert [r["name"] for r in second["run"]["repacked_shards"]] == [name]
    assert second["run"]["repacked_shards"][0]["changed"] == [clip["route"]]
    assert [s["key"] for s in second["skipped"] if s["reason"] == "corrupt_jpeg"] == [key]
    assert_consistent(out, second)


def test_an_appended_line_is_packed_and_accounted(src, tmp_path):
    out = tmp_path / "out"
    fixed = {"shards": {"clips_per_shard": 2, "num_shards": {"train": 2, "val": 1}}}  # the new clip shifts chunks
    first = pack(src, out, **fixed)
    edit_navigation(src, lambda entries: entries + [dict(entries[1])])
    second = pack(src, out, **fixed)
    assert second["source_clips"] == second["written_clips"] == first["written_clips"] + 1
    assert_consistent(out, second)


def test_dropped_lines_leave_no_stale_shards(src, tmp_path):
    out = tmp_path / "out"
    first = pack(src, out)
    edit_navigation(src, lambda entries: entries[:2])
    second = pack(src, out)
    assert second["written_clips"] == 2 and len(second["shards"]) < len(first["shards"])
    assert sorted(p.name for p in out.glob("*.tar")) == sorted(s["name"] for s in second["shards"])
    assert set(second["run"]["removed_shards"]) == {s["name"] for s in first["shards"]} - {
        s["name"] for s in second["shards"]}
    assert_consistent(out, second)


def test_a_shard_replaced_on_disk_is_repacked_not_trusted(src, tmp_path):
    out = tmp_path / "out"
    first = pack(src, out)
    shard = out / first["shards"][0]["name"]
    shard.write_bytes(b"\0" * shard.stat().st_size)  # same size, other bytes
    second = pack(src, out)
    assert second["run"]["resumed_shards"] == len(first["shards"]) - 1
    assert [s["sha256"] for s in second["shards"]] == [s["sha256"] for s in first["shards"]]
    assert_consistent(out, second)
