"""`lad-data pack` end to end on generated LMDrive-layout routes: values, reproducibility, resume, accounting.

The generator drives known manoeuvres at 6 m/s, so expert waypoints on a straight stretch are exactly
(3, 0), (6, 0), ..., (15, 0) m in the ego frame (x forward, y left) whatever the random start heading.
"""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest

from data_tools.packing import load_pack_config, pack_dataset
from data_tools.testgen import archive_route, generate_routes
from lad_drive.constants import CAMERA_VIEWS, LATERAL_ACTION_INDEX
from lad_drive.data import read_clips
from lad_drive.data.frames import gps_to_ego

SMALL = {
    "cameras": {"front_resize": [43, 32], "front_crop": 32, "side_resize": [22, 16], "side_crop": 16,
                "center_size": 16},
    "shards": {"clips_per_shard": 3, "num_shards": {"train": None, "val": None}},
}


def small_config(**extra) -> dict:
    overrides = json.loads(json.dumps(SMALL))
    overrides.update(extra)
    return load_pack_config("default", overrides)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("routes")
    routes = generate_routes(root, 6, seed=3, image_size=(48, 36), lidar_points=150, scene_graph=True)
    return root, routes


@pytest.fixture(scope="module")
def packed(dataset, tmp_path_factory):
    root, routes = dataset
    out = tmp_path_factory.mktemp("shards")
    manifest = pack_dataset(root, out, small_config(), workers=1, progress=False)
    clips = {c["key"]: c for c in read_clips(sorted(str(p) for p in out.glob("*.tar")))}
    return out, manifest, clips, {r.name: r for r in routes}


def test_every_clip_is_written_and_counted(packed):
    _, manifest, clips, routes = packed
    assert manifest["source_clips"] == 2 * len(routes) == manifest["written_clips"] == len(clips)
    assert manifest["skipped_clips"] == 0 and manifest["skip_reasons"] == {}
    assert sum(s["num_samples"] for s in manifest["shards"]) == len(clips)
    assert all(len(s["sha256"]) == 64 for s in manifest["shards"])
    # Weathers 12 and 20 are LMDrive validation weathers: their routes land in val shards only.
    for clip in clips.values():
        assert clip["split"] == ("val" if clip["weather"] in (12, 13, 20) else "train")
        assert "." not in clip["key"]


def test_clip_matches_contract_c1(packed):
    _, _, clips, _ = packed
    clip = next(iter(clips.values()))
    T = len(clip["frame_ids"])
    assert 4 <= T <= 40 and np.all(np.diff(clip["frame_ids"]) == 2)  # 0.2 s between clip frames
    assert clip["waypoints"].shape == (T, 5, 2) and clip["waypoints"].dtype == np.float32
    assert clip["waypoint_mask"].shape == (T, 5) and clip["waypoint_mask"].dtype == bool
    for name in ("lateral_action", "longitudinal_action", "gt_command", "light_state"):
        assert clip[name].shape == (T,) and clip[name].dtype == np.int64
    for name in ("speed", "yaw", "yaw_rate"):
        assert clip[name].shape == (T,) and clip[name].dtype == np.float32
    assert clip["target_point"].shape == (T, 2)
    assert clip["rgb_front"].shape == (T, 32, 32, 3) and clip["rgb_front"].dtype == np.uint8
    for view in CAMERA_VIEWS[1:]:
        assert clip[f"rgb_{view}"].shape == (T, 16, 16, 3)
    assert len(clip["lidar"]) == T and all(p.dtype == np.float32 and p.shape[1] == 4 for p in clip["lidar"])
    assert len(clip["actors"]) == T and all(a.shape[1] == 7 for a in clip["actors"])
    assert clip["yaw"][0] == 0.0  # yaw is relative to the clip's first frame
    assert "[" not in clip["instruction"] and clip["instruction"]
    assert len(clip["scene_graph"]) == T and json.loads(clip["scene_graph"][0])["nodes"]
    assert np.isnan(clip["road_bev"]).all()  # LMDrive data has no drivable-area grids: unknown


def test_waypoints_on_a_straight_stretch_are_hand_computable(packed):
    _, _, clips, _ = packed
    lead_in = [c for k, c in clips.items() if k.endswith("_c0000")]
    assert lead_in
    expected = np.array([[3.0, 0.0], [6.0, 0.0], [9.0, 0.0], [12.0, 0.0], [15.0, 0.0]])
    for clip in lead_in:
        # The first 35 m are straight; at 6 m/s frame t is at 0.6 t m, so frames t <= 33 see only straight road.
        for i, t in enumerate(clip["frame_ids"]):
            if t <= 33:
                np.testing.assert_allclose(clip["waypoints"][i], expected, atol=0.02)
            if t <= 25:  # the route target point sits 20 m ahead on the path
                np.testing.assert_allclose(clip["target_point"][i], [20.0, 0.0], atol=0.02)
        np.testing.assert_allclose(clip["speed"], 6.0)


def test_waypoints_match_the_generator_truth_through_the_turn(packed):
    _, _, clips, routes = packed
    for key, clip in clips.items():
        route = routes[clip["route"]]
        n = route.num_frames
        for i, t in enumerate(clip["frame_ids"]):
            future = np.minimum(t + np.array([5, 10, 15, 20, 25]), n - 1)
            expected = gps_to_ego(route.gps[future], route.gps[t], route.theta[t])
            np.testing.assert_allclose(clip["waypoints"][i], expected, atol=1e-3, err_msg=key)
    turn = next(c for c in clips.values() if routes[c["route"]].maneuver == "turn_left" and c["key"].endswith("c0001"))
    # Left turn: the future bends to the left (y > 0) and the heading grows counter-clockwise.
    assert turn["waypoints"][:, -1, 1].max() > 3.0
    assert turn["yaw"][-1] > math.radians(45)
    assert (turn["lateral_action"] == LATERAL_ACTION_INDEX["LEFT"]).any()


def test_waypoint_mask_marks_futures_past_the_route_end(dataset, tmp_path):
    root, routes = dataset
    # Pack only the last clip of route 0 with its window pushed to the route end.
    nav = [json.loads(line) for line in (root / "navigation_instruction_list.txt").read_text().splitlines()]
    entry = dict(nav[1], start_frame=routes[0].num_frames - 30, end_frame=routes[0].num_frames - 1)
    src = tmp_path / "src"
    src.mkdir()
    (src / routes[0].name).symlink_to(routes[0].path)
    (src / "navigation_instruction_list.txt").write_text(json.dumps(entry) + "\n")
    pack_dataset(src, tmp_path / "out", small_config(), progress=False)
    clip = next(read_clips(str(tmp_path / "out" / "train-000000.tar")))
    n = routes[0].num_frames
    for i, t in enumerate(clip["frame_ids"]):
        np.testing.assert_array_equal(clip["waypoint_mask"][i], t + np.array([5, 10, 15, 20, 25]) <= n - 1)
    assert not clip["waypoint_mask"][-1].all()
    # Clamped to the last frame: positions past the end repeat the route's final position.
    last = clip["waypoints"][-1][~clip["waypoint_mask"][-1]]
    assert np.allclose(last, last[0])


def test_lidar_is_merged_in_ego_axes_and_actors_in_ego_frame(packed):
    _, _, clips, _ = packed
    clip = next(c for c in clips.values() if c["frame_ids"][0] > 0)
    points = clip["lidar"][0]
    # Ego points (|x|, |y| < 1.2 m) are gone; the generator's landmark at (10, 5, -1) m ego is found.
    assert not ((np.abs(points[:, 0]) < 1.2) & (np.abs(points[:, 1]) < 1.2)).any()
    assert np.min(np.linalg.norm(points[:, :3] - [10.0, 5.0, -1.0], axis=1)) < 0.02
    # lidar[t] (front half) + lidar_odd[t-1] (rear half): both halves present.
    assert (points[:, 0] > 3).any() and (points[:, 0] < -3).any()
    vehicle = clip["actors"][0][clip["actors"][0][:, 6] == 0]
    # The lead vehicle drives 15 m ahead on the path; on the straight lead-in it is straight ahead.
    lead_in = next(c for k, c in clips.items() if k.endswith("_c0000"))
    lead = lead_in["actors"][0][lead_in["actors"][0][:, 6] == 0][0]
    np.testing.assert_allclose(lead[[0, 1, 2]], [15.0, 0.0, 0.0], atol=0.05)
    np.testing.assert_allclose(lead[[3, 4, 5]], [4.4, 2.0, 6.0], atol=1e-4)
    assert len(vehicle) == 1


def test_notice_and_traffic_light_are_carried(packed):
    _, _, clips, routes = packed
    turn = next(c for c in clips.values() if routes[c["route"]].maneuver == "turn_left" and c["key"].endswith("c0001"))
    notice = turn["notice"]
    assert notice["instruction_id"] == 57 and notice["text"]
    assert turn["frame_ids"][notice["frame_offset"]] >= notice["frame_id"] > turn["frame_ids"][notice["frame_offset"] - 1]
    assert set(np.unique(turn["light_state"])) <= {-1, 0, 2} and (turn["light_state"] >= 0).any()


def test_packing_is_reproducible_across_worker_counts(dataset, packed, tmp_path):
    root, _ = dataset
    out_dir, manifest, _, _ = packed
    again = pack_dataset(root, tmp_path / "two", small_config(), workers=2, progress=False)
    assert [s["sha256"] for s in again["shards"]] == [s["sha256"] for s in manifest["shards"]]


def test_resume_after_interruption_keeps_finished_shards(dataset, tmp_path):
    root, _ = dataset
    out = tmp_path / "out"
    first = pack_dataset(root, out, small_config(), progress=False)
    # Simulate a crash: one shard never got renamed into place, one temporary file was left behind.
    lost = first["shards"][1]["name"]
    (out / lost).unlink()
    (out / f".{lost}.tmp").write_bytes(b"partial")
    second = pack_dataset(root, out, small_config(), progress=False)
    assert second["run"]["resumed_shards"] == len(first["shards"]) - 1
    assert [s["sha256"] for s in second["shards"]] == [s["sha256"] for s in first["shards"]]
    assert not list(out.glob(".*.tmp"))


def test_a_different_config_in_the_same_folder_is_refused(dataset, tmp_path):
    from lad_drive.errors import CommandError

    root, _ = dataset
    pack_dataset(root, tmp_path / "out", small_config(), progress=False)
    with pytest.raises(CommandError, match="different config"):
        pack_dataset(root, tmp_path / "out", small_config(seed=7), progress=False)
    manifest = pack_dataset(root, tmp_path / "out", small_config(seed=7), progress=False, overwrite=True)
    assert manifest["config"]["seed"] == 7


def test_gt_command_label_source(dataset, packed, tmp_path):
    root, _ = dataset
    _, _, geometric, routes = packed
    pack_dataset(root, tmp_path / "gt", small_config(label_source="gt_command"), progress=False)
    clips = {c["key"]: c for c in read_clips(sorted(str(p) for p in (tmp_path / "gt").glob("*.tar")))}
    for key, clip in clips.items():
        np.testing.assert_array_equal(clip["lateral_action"], clip["gt_command"] - 1)
        np.testing.assert_array_equal(clip["waypoints"], geometric[key]["waypoints"])


def test_archives_give_byte_identical_shards(dataset, packed, tmp_path):
    root, routes = dataset
    _, manifest, _, _ = packed
    src = tmp_path / "archived"
    src.mkdir()
    for name in ("navigation_instruction_list.txt", "notice_instruction_list.json", "dataset_index.txt"):
        (src / name).write_bytes((root / name).read_bytes())
    for r in routes:
        shutil.copytree(r.path, src / r.name)
        archive_route(src / r.name)
    assert not [p for p in src.iterdir() if p.is_dir()]
    again = pack_dataset(src, tmp_path / "out", small_config(), progress=False)
    assert [s["sha256"] for s in again["shards"]] == [s["sha256"] for s in manifest["shards"]]


def test_fixed_shard_counts_for_ddp(dataset, tmp_path):
    root, _ = dataset
    cfg = small_config(shards={"clips_per_shard": 100, "num_shards": {"train": 4, "val": 2}})
    manifest = pack_dataset(root, tmp_path / "out", cfg, progress=False)
    assert manifest["splits"]["train"]["shards"] == [f"train-{i:06d}.tar" for i in range(4)]
    assert manifest["splits"]["val"]["shards"] == ["val-000000.tar", "val-000001.tar"]
    counts = [s["num_samples"] for s in manifest["shards"] if s["split"] == "train"]
    assert max(counts) - min(counts) <= 1  # equal shares, so DDP ranks see the same number of clips


def test_webdataset_pipeline_sees_the_same_clips(packed):
    import webdataset as wds

    from lad_drive.data import decode_clip

    out, _, clips, _ = packed
    urls = sorted(str(p) for p in out.glob("*.tar"))
    # A training pipeline builds its own WebDataset (resampling, node splitting) and maps decode_clip.
    dataset = wds.WebDataset(urls, shardshuffle=False, empty_check=False).map(decode_clip)
    streamed = {c["key"]: c for c in dataset}
    assert streamed.keys() == clips.keys()
    key = next(iter(clips))
    np.testing.assert_array_equal(streamed[key]["rgb_front"], clips[key]["rgb_front"])
    via_kwargs = {c["key"] for c in read_clips(urls, nodesplitter=wds.single_node_only)}
    assert via_kwargs == clips.keys()
