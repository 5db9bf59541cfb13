"""`lad-data synth` writes routes EXACTLY in the LMDrive layout (folders, files, keys, units, side files)."""

from __future__ import annotations

import json
import math
import re

import cv2
import numpy as np
import pytest

from data_tools.cli import main as lad_data
from lad_drive.constants import WAYPOINT_FRAME_OFFSETS
from lad_drive.data.frames import carla_world_to_gps, carla_yaw_to_compass, gps_to_ego
from lad_drive.data.instructions import InstructionTable

ROUTE_NAME = re.compile(r"^routes_town(\d{2})_(tiny|short|long)_w(\d{1,2})_\d{2}_\d{2}_\d{2}_\d{2}_\d{2}$")
SMALL = ["--suite", "tiny", "--set", "sensors.cameras.width=64", "--set", "sensors.cameras.height=48",
         "--set", "recorder.preview_routes=1"]
MEASUREMENT_KEYS = {
    "gps_x", "gps_y", "x", "y", "theta", "speed", "target_speed", "x_command", "y_command", "command",
    "gt_command", "near_node_x", "near_node_y", "near_command", "far_node_x", "far_node_y", "far_command",
    "future_waypoints", "steer", "throttle", "brake", "is_junction", "is_vehicle_present", "is_bike_present",
    "is_lane_vehicle_present", "is_junction_vehicle_present", "is_pedestrian_present", "is_red_light_present",
    "is_stop_sign_present", "should_slow", "should_brake", "affected_light_id", "weather", "weather_id",
}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth") / "embedded"
    assert lad_data(["synth", str(root), "--routes", "3", "--seed", "11", "--workers", "2", "--no-progress", *SMALL]) == 0
    return root


def routes_of(root):
    return [line.split() for line in (root / "dataset_index.txt").read_text().splitlines()]


def test_route_folders_and_per_frame_files(dataset):
    index = routes_of(dataset)
    assert len(index) >= 2
    for name, n in index:
        n = int(n)
        assert ROUTE_NAME.match(name), name
        route = dataset / name
        for folder, ext in (("rgb_full", "jpg"), ("lidar", "npy"), ("lidar_odd", "npy"), ("measurements_full", "json"),
                            ("road_bev", "png")):
            files = sorted(p.name for p in (route / folder).iterdir())
            assert files == [f"{t:04d}.{ext}" for t in range(n)], f"{name}/{folder}"
        rgb = cv2.imread(str(route / "rgb_full" / "0000.jpg"))
        assert rgb.shape == (4 * 48, 64, 3), "front, left, right, rear stacked vertically"
        for folder in ("lidar", "lidar_odd"):
            cloud = np.load(route / folder / "0003.npy", allow_pickle=False)
            assert cloud.dtype == np.float16 and cloud.ndim == 2 and cloud.shape[1] == 4 and len(cloud) > 100
        assert len(json.loads((route / "measurements_all.json").read_text())) == n
    assert (dataset / "synth_preview.jpg").is_file()


def test_measurements_have_every_key_with_plausible_units(dataset):
    name, n = routes_of(dataset)[0]
    measurements = json.loads((dataset / name / "measurements_all.json").read_text())
    full = json.loads((dataset / name / "measurements_full" / "0010.json").read_text())
    assert MEASUREMENT_KEYS <= set(full) and {"actors_data", "stop_sign"} <= set(full)
    for m in measurements:
        assert MEASUREMENT_KEYS <= set(m)
        assert 0.0 <= m["speed"] < 12.0  # m/s: the expert cruises at 6.5
        assert -math.pi <= m["theta"] <= math.pi
        assert [m["gps_x"], m["gps_y"]] == pytest.approx([float(v) for v in carla_world_to_gps(m["x"], m["y"])])
        assert 1 <= m["gt_command"] <= 6 and 1 <= m["command"] <= 6
        assert -1 <= m["steer"] <= 1 and 0 <= m["throttle"] <= 1 and 0 <= m["brake"] <= 1
        assert 0 <= m["weather_id"] <= 20
        assert isinstance(m["is_junction"], bool)
    assert max(m["speed"] for m in measurements) > 4.0
    for actor in full["actors_data"].values():
        assert actor["tpe"] == 0 and len(actor["loc"]) == 3 and len(actor["box"]) == 3
        assert np.linalg.norm(actor["ori"]) == pytest.approx(1.0)
        assert 1.0 < actor["box"][0] < 4.0, "box = half extents (m)"


def test_recorded_path_is_consistent_with_gnss_speed_and_compass(dataset):
    """The LMDrive supervision (gps_to_ego of future gps at t+5..t+25) matches the speeds the car reported."""
    name, n = routes_of(dataset)[0]
    ms = json.loads((dataset / name / "measurements_all.json").read_text())
    gps = np.array([[m["gps_x"], m["gps_y"]] for m in ms])
    theta = np.array([m["theta"] for m in ms])
    speed = np.array([m["speed"] for m in ms])
    for t in range(0, len(ms) - 26, 7):
        wp = gps_to_ego(gps[[t + k for k in WAYPOINT_FRAME_OFFSETS]], gps[t], theta[t])
        first = wp[0]
        travelled = speed[t:t + 5].mean() * 0.5  # 5 frames at 10 Hz
        assert first[0] == pytest.approx(travelled, abs=0.35), "forward = distance driven in 0.5 s"
        assert abs(first[1]) < 0.5 + 0.2 * abs(first[0]), "no sideways jump"
    theta_from_world = carla_yaw_to_compass(np.arctan2(np.diff([m["y"] for m in ms]), np.diff([m["x"] for m in ms])))
    # The centre of a kinematic bicycle slips sideways in curves (velocity = heading + beta): compare the compass
    # with the direction of motion where the wheels are straight.
    straight = np.abs(np.array([m["steer"] for m in ms[:-1]])) < 0.02
    moving = (speed[:-1] > 2.0) & straight
    assert moving.sum() > 20
    err = np.abs((theta_from_world[moving] - theta[:-1][moving] + np.pi) % (2 * np.pi) - np.pi)
    assert np.median(err) < 0.05


def test_navigation_instruction_list_segments_are_valid(dataset):
    table = InstructionTable.load()
    lengths = dict((name, int(n)) for name, n in routes_of(dataset))
    entries = [json.loads(line) for line in (dataset / "navigation_instruction_list.txt").read_text().splitlines()]
    assert entries
    by_route: dict[str, list[dict]] = {}
    for e in entries:
        assert set(e) == {"start_frame", "end_frame", "instruction_args", "instruction", "instruction_id", "town_id",
                          "weather_id", "route_path", "route_frames", "bad_case"}
        assert e["bad_case"] == "False" and e["route_path"] in lengths
        assert e["route_frames"] == lengths[e["route_path"]]
        assert 0 <= e["start_frame"] < e["end_frame"] < e["route_frames"]
        assert e["end_frame"] - e["start_frame"] + 1 >= 32, "LMDrive clips are at least 32 frames"
        assert table.rule(e["instruction_id"]) == e["instruction"]
        assert e["instruction"].endswith("-dis") == bool(e["instruction_args"])
        m = ROUTE_NAME.match(e["route_path"])
        assert (int(m.group(1)), int(m.group(3))) == (e["town_id"], e["weather_id"])
        by_route.setdefault(e["route_path"], []).append(e)
    for segments in by_route.values():
        for a, b in zip(segments, segments[1:]):
            assert a["end_frame"] < b["start_frame"], "segments are ordered and do not overlap"
    notices = json.loads((dataset / "notice_instruction_list.json").read_text())
    for route, items in notices.items():
        for item in items:
            assert item["route_path"] == route and 0 <= item["frame_id"] < lengths[route]
            assert table.rule(item["instruction_id"]) == item["instruction"] and item["instruction_args"] == []


def expected_road_option(rule: str) -> int | None:
    """The RoadOption a manoeuvre instruction announces (roundabout exits 1/2/3 = right/straight/left)."""
    parts = rule.split("-")
    if rule.startswith(("Turn-02", "Turn-03", "Turn-04")):
        return {"L": 1, "R": 2, "S": 3}[parts[2]]
    if rule.startswith("Turn-05"):
        return {"1": 2, "2": 3, "3": 1}[parts[2]]
    if rule.startswith("Follow-01"):
        return {"L": 5, "R": 6}[parts[2]]
    return None


def test_manoeuvre_instructions_sit_where_the_car_manoeuvres(dataset):
    """A Turn/lane-change segment covers the frames whose gt_command is that manoeuvre, and none before it."""
    entries = [json.loads(line) for line in (dataset / "navigation_instruction_list.txt").read_text().splitlines()]
    checked = 0
    for e in entries:
        option = expected_road_option(e["instruction"])
        if option is None:
            continue
        ms = json.loads((dataset / e["route_path"] / "measurements_all.json").read_text())
        inside = [m["gt_command"] for m in ms[e["start_frame"]:e["end_frame"] + 1]]
        assert option in inside, e["instruction"]
        assert all(m["gt_command"] != option for m in ms[:e["start_frame"]]), "announced before it happens"
        if e["instruction"].endswith("-dis"):
            assert e["instruction_args"][0] > 0
        checked += 1
    assert checked >= 3, "seed 11 draws a roundabout, a signalised intersection and a lane change"
    assert any(e["instruction"].startswith("Turn-03") for e in entries), "traffic-light turns are Turn-03"


def test_traffic_lights_appear_in_actors_and_notices(dataset):
    """A light affecting the ego is an actors_data entry (tpe 2, sta = state) named by affected_light_id,
    and approaching it gives a Notice-08-R/G/Y."""
    notices = json.loads((dataset / "notice_instruction_list.json").read_text())
    light_notices = [n for items in notices.values() for n in items if n["instruction"].startswith("Notice-08")]
    assert light_notices
    n = light_notices[0]
    full = json.loads((dataset / n["route_path"] / "measurements_full" / f"{n['frame_id']:04d}.json").read_text())
    light = full["actors_data"][str(full["affected_light_id"])]
    assert light["tpe"] == 2
    assert n["instruction"] == {0: "Notice-08-R", 1: "Notice-08-Y", 2: "Notice-08-G"}[light["sta"]]
    assert (full["is_red_light_present"] == [full["affected_light_id"]]) == (light["sta"] == 0)


def test_same_seed_gives_identical_files(dataset, tmp_path):
    again = tmp_path / "again"
    assert lad_data(["synth", str(again), "--routes", "1", "--seed", "11", "--no-progress", *SMALL]) == 0
    name, n = routes_of(again)[0]
    assert name == routes_of(dataset)[0][0]
    for rel in ("measurements_all.json", "lidar/0007.npy", "lidar_odd/0007.npy", "rgb_full/0007.jpg"):
        assert (again / name / rel).read_bytes() == (dataset / name / rel).read_bytes(), rel


def test_bad_input_is_one_line_and_exit_code_2(dataset, tmp_path, capsys):
    assert lad_data(["synth", str(tmp_path / "x"), "--routes", "0"]) == 2
    assert lad_data(["synth", str(dataset), "--routes", "1"]) == 2, "refuses to overwrite a dataset"
    assert lad_data(["synth", str(tmp_path / "y"), "--suite", "medium"]) == 2
    assert lad_data(["synth", str(tmp_path / "z"), "--set", "nonsense"]) == 2
    assert lad_data(["synth", str(tmp_path / "w"), "--routes", "1", "--no-progress",
                     "--set", "sensors.cameras.width=4"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("lad-data synth: error:") == 5
    assert "sensors.cameras" in err, "the message names the config key to fix"


def test_the_drivable_area_grids_travel_into_the_shards(dataset, tmp_path):
    """road_bev/%04d.png (the embedded world's drivable area, not an LMDrive file) becomes each clip's road_bev
    [T, C, C]; data without it (LMDrive's) reads as unknown (NaN) — tests/test_data_pack.py packs such data."""
    import glob

    from data_tools.packing import load_pack_config, pack_dataset
    from lad_drive.constants import ROAD_BEV_CELLS
    from lad_drive.data.reader import read_clips

    pack_dataset(dataset, tmp_path / "shards", load_pack_config("embedded"), progress=False)
    clips = list(read_clips(sorted(glob.glob(str(tmp_path / "shards" / "*.tar"))), decode=False))
    assert clips
    for clip in clips:
        road = clip["road_bev"]
        assert road.shape == (len(clip["frame_ids"]), ROAD_BEV_CELLS, ROAD_BEV_CELLS)
        assert set(np.unique(road)) <= {0.0, 1.0} and 0.0 < road.mean() < 1.0
        route = dataset / clip["route"]
        first = cv2.imread(str(route / "road_bev" / f"{clip['frame_ids'][0]:04d}.png"), cv2.IMREAD_UNCHANGED)
        assert np.array_equal(road[0], first)
