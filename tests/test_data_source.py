"""Reading the LMDrive layout: folders and streamed archives give the same bytes; routes are found by name."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from data_tools.actors import actors_to_ego, light_state
from data_tools.cli import main as lad_data
from data_tools.lmdrive_source import (
    ArchiveRoute,
    DatasetRoot,
    FolderRoute,
    SourceError,
    load_measurements,
    town_and_weather,
    wanted_members,
)
from data_tools.testgen import archive_route, generate_routes


@pytest.fixture(scope="module")
def routes(tmp_path_factory):
    root = tmp_path_factory.mktemp("routes")
    return root, generate_routes(root, 2, seed=2, image_size=(32, 24), lidar_points=40, scene_graph=True)


def test_generator_writes_the_lmdrive_layout(routes):
    root, generated = routes
    r = generated[0]
    for sub in ("rgb_full", "lidar", "lidar_odd", "measurements_full", "scene_graph"):
        assert len(list((r.path / sub).iterdir())) == r.num_frames
    image = cv2.imread(str(r.path / "rgb_full" / "0000.jpg"))
    assert image.shape == (4 * 24, 32, 3)  # 4 views stacked vertically
    lidar = np.load(r.path / "lidar" / "0000.npy")
    assert lidar.dtype == np.float16 and lidar.shape[1] == 4
    full = json.loads((r.path / "measurements_full" / "0000.json").read_text())
    assert {"gps_x", "gps_y", "theta", "x_command", "gt_command", "actors_data", "is_junction"} <= set(full)
    assert len(json.loads((r.path / "measurements_all.json").read_text())) == r.num_frames
    nav = [json.loads(line) for line in (root / "navigation_instruction_list.txt").read_text().splitlines()]
    assert len(nav) == 4 and {"start_frame", "end_frame", "instruction_args", "instruction_id"} <= set(nav[0])
    assert (root / "dataset_index.txt").read_text().split()[:2] == [r.name, str(r.num_frames)]


def test_archive_is_streamed_and_keeps_only_wanted_frames(routes, tmp_path):
    _, generated = routes
    copy = tmp_path / generated[0].name
    shutil.copytree(generated[0].path, copy)
    archive = archive_route(copy)
    folder = FolderRoute(generated[0].path)
    streamed = ArchiveRoute(archive, wanted_members([3, 4]))
    assert streamed.read("rgb_full/0003.jpg") == folder.read("rgb_full/0003.jpg")
    assert streamed.exists("lidar_odd/0004.npy") and not streamed.exists("rgb_full/0010.jpg")
    assert load_measurements(streamed) == load_measurements(folder)
    with pytest.raises(SourceError) as err:
        streamed.read("rgb_full/0010.jpg")
    assert err.value.reason == "missing_file"


@pytest.mark.parametrize("fraction", [0.2, 0.5, 0.95])
def test_a_truncated_archive_is_unreadable_wherever_it_was_cut(routes, tmp_path, fraction):
    _, generated = routes
    copy = tmp_path / generated[1].name
    shutil.copytree(generated[1].path, copy)
    archive = archive_route(copy)
    archive.write_bytes(archive.read_bytes()[: int(archive.stat().st_size * fraction)])
    with pytest.raises(SourceError) as err:
        ArchiveRoute(archive, wanted_members([0]))
    assert err.value.reason == "unreadable_archive" and archive.name in err.value.detail


def test_routes_are_found_in_nested_folders_and_as_archives(routes, tmp_path):
    root, generated = routes
    nested = tmp_path / "dataset"
    (nested / "sub-0" / "data").mkdir(parents=True)
    shutil.copytree(generated[0].path, nested / "sub-0" / "data" / generated[0].name)
    shutil.copytree(generated[1].path, nested / "sub-0" / "data" / generated[1].name)
    archive_route(nested / "sub-0" / "data" / generated[1].name)
    shutil.copy(root / "navigation_instruction_list.txt", nested)
    ds = DatasetRoot(nested)
    assert ds.locate(generated[0].name).is_dir()
    assert ds.locate(generated[1].name).name.endswith(".tar.zst")
    assert ds.locate("routes_town99_short_w0_nothing") is None


def test_town_and_weather_come_from_the_route_name():
    assert town_and_weather("routes_town05_long_w12_05_15_12_34_56") == (5, 12)
    assert town_and_weather("something_else") == (-1, -1)


def test_actors_are_converted_to_the_ego_frame():
    # Ego at CARLA world (0, 0) facing east (CARLA yaw 0 -> compass pi/2). CARLA y points right of x (south).
    actors = {
        "1": {"loc": [10.0, -5.0, 0.0], "ori": [0.0, -1.0, 0.0], "box": [2.0, 1.0, 0.8], "vel": [3.0, 4.0, 0], "tpe": 0},
        "2": {"loc": [0.0, 5.0, 0.0], "ori": [1.0, 0.0, 0.0], "box": [0.3, 0.3, 0.9], "vel": [0, 0, 0], "tpe": 1},
        "3": {"loc": [5.0, 0.0, 0.0], "ori": [1.0, 0.0, 0.0], "box": [0.5, 0.5, 2.0], "vel": [0, 0, 0], "tpe": 2, "sta": 0},
    }
    out = actors_to_ego(actors, (0.0, 0.0), np.pi / 2)
    assert out.shape == (2, 7)  # the traffic light is not an actor row
    # 10 m ahead, 5 m to the left (world y = -5 is north = left of an east-facing car), facing north = +90 deg.
    np.testing.assert_allclose(out[0], [10.0, 5.0, np.pi / 2, 4.0, 2.0, 5.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(out[1][:3], [0.0, -5.0, 0.0], atol=1e-6)
    assert light_state(actors, 3) == 0 and light_state(actors, "3") == 0
    assert light_state(actors, None) == -1 and light_state(actors, 1) == -1  # 1 is a vehicle, not a light


def test_testgen_cli_writes_routes(tmp_path, capsys):
    assert lad_data(["testgen", str(tmp_path / "d"), "--routes", "1", "--image-size", "32x24",
                     "--lidar-points", "20", "--archives"]) == 0
    assert len(list((tmp_path / "d").glob("*.tar.zst"))) == 1
    assert lad_data(["testgen", str(tmp_path / "e"), "--routes", "0"]) == 2
