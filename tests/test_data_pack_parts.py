"""`lad-data pack --part i/n` + `lad-data pack-merge`: a pack split over n tasks (a SLURM array) and merged is the
single-node pack, byte for byte: the same shard files and the same manifest (all but ``run``, which describes the
invocation: seconds, workers, parts)."""

from __future__ import annotations

import json

import pytest
from test_reliability_pack import SMALL  # the small pack config (64 px crops would not fit the generated views)

from data_tools.cli import main as lad_data
from data_tools.packing import PART_FILE, load_pack_config, merge_pack_parts, pack_dataset
from data_tools.testgen import generate_routes
from lad_drive.errors import CommandError
from lad_drive.parts import parse_part


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("routes")
    generate_routes(root, 5, seed=4, image_size=(48, 36), lidar_points=100)
    return root


@pytest.fixture(scope="module")
def single(dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("single")
    pack_dataset(dataset, out, load_pack_config("default", SMALL), progress=False)
    return out


def shard_bytes(folder) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.tar"))}


def manifest_without_run(folder) -> str:
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest.pop("run")
    return json.dumps(manifest, indent=1, sort_keys=True)


def pack_parts(dataset, tmp_path, n: int) -> list:
    """Every part of ``n`` in a folder of its own (own lock), as the tasks of a SLURM array would."""
    folders = [tmp_path / f"part{i}" for i in range(n)]
    for i, folder in enumerate(folders):
        pack_dataset(dataset, folder, load_pack_config("default", SMALL), progress=False, part=(i, n))
    return folders


@pytest.mark.parametrize("n", [1, 3])
def test_parts_merged_are_the_single_node_pack_byte_for_byte(dataset, single, tmp_path, n):
    folders = pack_parts(dataset, tmp_path, n)
    assert all((f / PART_FILE).is_file() and not (f / "manifest.json").exists() for f in folders)
    assert all(list(f.glob("*.tar")) for f in folders)
    assert sum(len(list(f.glob("*.tar"))) for f in folders) == len(list(single.glob("*.tar")))  # disjoint, complete
    manifest = merge_pack_parts(tmp_path / "merged", list(reversed(folders)))
    assert manifest["run"]["parts"] == n
    assert shard_bytes(tmp_path / "merged") == shard_bytes(single)
    assert manifest_without_run(tmp_path / "merged") == manifest_without_run(single)
    assert not any((f / PART_FILE).exists() or list(f.glob("*.tar")) for f in folders)  # moved, not copied


def test_a_merged_folder_resumes_as_a_single_node_pack(dataset, single, tmp_path):
    merge_pack_parts(tmp_path / "merged", pack_parts(dataset, tmp_path, 2))
    again = pack_dataset(dataset, tmp_path / "merged", load_pack_config("default", SMALL), progress=False)
    assert again["run"]["resumed_shards"] == len(again["shards"])
    assert shard_bytes(tmp_path / "merged") == shard_bytes(single)


def test_the_cli_packs_parts_and_merges_them(dataset, single, tmp_path, capsys):
    small = tmp_path / "small.yaml"
    small.write_text(json.dumps(SMALL))
    for i in range(2):
        assert lad_data(["pack", str(dataset), str(tmp_path / f"p{i}"), "--config", str(small), "--part", f"{i}/2",
                         "--no-progress"]) == 0
    assert lad_data(["pack-merge", str(tmp_path / "out"), str(tmp_path / "p0"), str(tmp_path / "p1"), "--copy"]) == 0
    assert "merged 2 parts" in capsys.readouterr().out
    assert shard_bytes(tmp_path / "out") == shard_bytes(single)
    assert (tmp_path / "p0" / PART_FILE).is_file()  # --copy leaves the parts as they were


def test_a_missing_or_foreign_part_is_refused(dataset, tmp_path):
    folders = pack_parts(dataset, tmp_path, 3)
    with pytest.raises(CommandError, match="parts 1/3 are missing"):
        merge_pack_parts(tmp_path / "out", [folders[0], folders[2]])
    other = tmp_path / "other"
    pack_dataset(dataset, other, load_pack_config("default", {**SMALL, "seed": 5}), progress=False, part=(1, 3))
    with pytest.raises(CommandError, match="different configs"):
        merge_pack_parts(tmp_path / "out", [folders[0], other, folders[2]])
    assert not (tmp_path / "out" / "manifest.json").exists()


def test_a_part_still_being_packed_is_not_merged(dataset, tmp_path):
    from data_tools.packing import _exclusive_writer

    folders = pack_parts(dataset, tmp_path, 2)
    with _exclusive_writer(folders[1]):  # what a running `pack --part 1/2` holds
        with pytest.raises(CommandError, match="being written"):
            merge_pack_parts(tmp_path / "out", folders)
    assert (folders[0] / PART_FILE).is_file()


@pytest.mark.parametrize("text", ["3/3", "1", "a/b", "-1/2", "0/0"])
def test_a_bad_part_is_a_one_line_error(text):
    with pytest.raises(CommandError, match="expected i/n"):
        parse_part(text)
