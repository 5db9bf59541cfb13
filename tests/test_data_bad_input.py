"""Bad input never crashes `lad-data pack`: each case is a counted skip with its reason, or a one-line error.

One dataset holds one broken route per case plus hand-made navigation lines; the manifest must name the
reason for every clip that could not be written and still account for every navigation line.
"""

from __future__ import annotations

import json
import math

import pytest

from data_tools.cli import main as lad_data
from data_tools.packing import load_pack_config, pack_dataset
from data_tools.testgen import archive_route, generate_routes
from lad_drive.errors import ConfigError

SMALL = {
    "cameras": {"front_resize": [43, 32], "front_crop": 32, "side_resize": [22, 16], "side_crop": 16,
                "center_size": 16},
}


def _frames_of_second_clip(route) -> list[int]:
    """Two frames (both parities) that the second clip of a route certainly uses (not the first clip)."""
    start = route.navigation[1]["start_frame"] + 40  # beyond the first clip's waypoint futures (+25)
    return [start, start + 1]


@pytest.fixture(scope="module")
def broken(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad")
    routes = generate_routes(root, 8, seed=5, image_size=(48, 36), lidar_points=100)
    r = {i: routes[i] for i in range(8)}
    for t in _frames_of_second_clip(r[0]):  # corrupt JPEG (truncated file)
        path = r[0].path / "rgb_full" / f"{t:04d}.jpg"
        path.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])
    for t in _frames_of_second_clip(r[1]):  # missing JPEG
        (r[1].path / "rgb_full" / f"{t:04d}.jpg").unlink()
    for t in _frames_of_second_clip(r[2]):  # truncated .npy
        path = r[2].path / "lidar" / f"{t:04d}.npy"
        path.write_bytes(path.read_bytes()[:100])
    for idx, change in ((3, lambda m: m.pop("theta")), (4, lambda m: m.update(gps_x=math.nan))):
        meas_path = r[idx].path / "measurements_all.json"
        meas = json.loads(meas_path.read_text())
        for t in _frames_of_second_clip(r[idx]):
            change(meas[t])  # missing measurement key / NaN position
        meas_path.write_text(json.dumps(meas))
    archive = archive_route(r[5].path)  # unreadable archive: truncated zstd stream
    archive.write_bytes(archive.read_bytes()[: archive.stat().st_size // 2])
    for sub in ("rgb_full", "lidar", "lidar_odd", "measurements_full"):  # empty route
        for p in (r[6].path / sub).iterdir():
            p.unlink()
    (r[6].path / "measurements_all.json").write_text("[]")
    good = r[7].navigation[1]
    extra = [
        dict(good, instruction_id=99),  # unknown instruction id
        dict(good, end_frame=r[7].num_frames + 50),  # route shorter than the clip
        dict(good, route_path="routes_town99_short_w1_missing"),  # route not found
        dict(good, instruction_id=7, instruction="Turn-02-L-dis", instruction_args=[]),  # [x] without argument
    ]
    with open(root / "navigation_instruction_list.txt", "a") as f:
        for entry in extra:
            f.write(json.dumps(entry) + "\n")
        f.write("{this line is not json\n")
    manifest = pack_dataset(root, tmp_path_factory.mktemp("out"), load_pack_config("default", SMALL), progress=False)
    return routes, manifest


def _reasons_by_route(manifest) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for s in manifest["skipped"]:
        out.setdefault(s["route"], set()).add(s["reason"])
    return out


@pytest.mark.parametrize(
    ("route_index", "reason"),
    [(0, "corrupt_jpeg"), (1, "missing_file"), (2, "corrupt_lidar"), (3, "missing_measurement_keys"),
     (4, "nan_measurement"), (5, "unreadable_archive"), (6, "empty_route")],
)
def test_broken_route_is_a_counted_skip_with_its_reason(broken, route_index, reason):
    routes, manifest = broken
    assert _reasons_by_route(manifest)[routes[route_index].name] == {reason}


def test_only_the_affected_clip_is_skipped(broken):
    routes, manifest = broken
    skipped_keys = {s["key"] for s in manifest["skipped"]}
    for i in range(5):  # per-frame damage in the second clip leaves the first clip of the route intact
        assert any(k.endswith("_c0001") and routes[i].name.replace(".", "_") in k for k in skipped_keys)
        assert not any(k.endswith("_c0000") and routes[i].name in k for k in skipped_keys)
    details = [s["detail"] for s in manifest["skipped"] if s["reason"] == "corrupt_jpeg"]
    assert details and "rgb_full/" in details[0]


@pytest.mark.parametrize(
    "reason",
    ["unknown_instruction_id", "route_shorter_than_clip", "route_not_found", "missing_instruction_args",
     "malformed_navigation_entry"],
)
def test_bad_navigation_lines_are_counted(broken, reason):
    _, manifest = broken
    assert manifest["skip_reasons"][reason] == 1


def test_accounting_is_exact(broken):
    routes, manifest = broken
    lines = 2 * len(routes) + 5
    assert manifest["source_clips"] == lines
    assert manifest["written_clips"] + manifest["skipped_clips"] == lines
    assert sum(manifest["skip_reasons"].values()) == manifest["skipped_clips"] == len(manifest["skipped"])
    # Routes 0-4 keep their first clip; route 7 is intact; 5 (archive) and 6 (empty) lose both clips.
    assert manifest["written_clips"] == 5 + 2


def test_missing_navigation_list_is_a_one_line_error(tmp_path, capsys):
    (tmp_path / "src").mkdir()
    code = lad_data(["pack", str(tmp_path / "src"), str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2
    assert "navigation_instruction_list.txt" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_missing_optional_side_files_are_warnings(tmp_path):
    generate_routes(tmp_path / "src", 1, seed=1, image_size=(48, 36), lidar_points=50)
    (tmp_path / "src" / "notice_instruction_list.json").unlink()
    (tmp_path / "src" / "dataset_index.txt").unlink()
    manifest = pack_dataset(tmp_path / "src", tmp_path / "out", load_pack_config("default", SMALL), progress=False)
    assert manifest["written_clips"] == 2
    assert any("notice_instruction_list.json" in w for w in manifest["warnings"])
    assert any("dataset_index.txt" in w for w in manifest["warnings"])


def test_cli_rejects_bad_arguments_without_traceback(tmp_path, capsys):
    generate_routes(tmp_path / "src", 1, seed=1, image_size=(48, 36), lidar_points=50)
    assert lad_data(["pack", str(tmp_path / "src"), str(tmp_path / "out"), "--config", "nope"]) == 2
    assert lad_data(["pack", str(tmp_path / "src"), str(tmp_path / "out"), "--workers", "0"]) == 2
    assert lad_data(["pack", str(tmp_path / "nowhere"), str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 3


def test_a_misspelt_or_mistyped_pack_key_fails_before_packing_naming_the_key(tmp_path):
    """The composed pack config is checked against data_tools/pack_schema.py (the packer's own dataclasses for
    clips, cameras and labeling) before a single clip is planned."""
    generate_routes(tmp_path / "src", 1, seed=1, image_size=(48, 36), lidar_points=50)
    for overrides, message in (({"shards": {"clip_per_shard": 8}},
                                r"pack config: Key 'clip_per_shard' not in 'Shards' \(key shards.clip_per_shard\)"),
                               ({"cameras": {"front_crop": "big"}}, r"'big'.*\(key cameras.front_crop\)"),
                               ({"labeling": {"turn_heading_deg": "steep"}}, r"key labeling.turn_heading_deg")):
        with pytest.raises(ConfigError, match=message):
            pack_dataset(tmp_path / "src", tmp_path / "out", load_pack_config("default", overrides), progress=False)
    assert not (tmp_path / "out" / "manifest.json").exists()
