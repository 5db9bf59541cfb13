"""`lad-data pack` never shares OUT, never reads outside the dataset root unasked, and never takes a look-alike
archive member for a frame; each refusal is one line with exit code 2."""

from __future__ import annotations

import io
import json
import shutil
import tarfile
import threading

import pytest
import zstandard

from data_tools import packing
from data_tools.cli import main as lad_data
from data_tools.lmdrive_source import ArchiveRoute, FolderRoute, wanted_members
from data_tools.testgen import generate_routes
from data_tools.verification import verify_shards

NAVIGATION = "navigation_instruction_list.txt"
SMALL = {
    "cameras": {"front_resize": [43, 32], "front_crop": 32, "side_resize": [22, 16], "side_crop": 16,
                "center_size": 16},
}
WAIT_S = 60  # generous bound on how long the blocked first writer waits; the test releases it at once


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    root = tmp_path_factory.mktemp("routes")
    routes = generate_routes(root, 1, seed=4, image_size=(48, 36), lidar_points=60)
    return root, routes[0]


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    return err


def test_a_second_writer_of_the_same_out_is_refused(generated, tmp_path, monkeypatch, capsys):
    root, _ = generated
    out, config = tmp_path / "out", tmp_path / "small.yaml"
    config.write_text(json.dumps(SMALL))  # JSON is YAML: both writers use the same config
    inside, release = threading.Event(), threading.Event()
    build = packing.build_sample
    first = threading.current_thread()

    def blocking_build(*args, **kwargs):
        if threading.current_thread() is not first and not inside.is_set():
            inside.set()  # the first writer now has its shard open as a temporary file
            release.wait(WAIT_S)
        return build(*args, **kwargs)

    monkeypatch.setattr(packing, "build_sample", blocking_build)
    result = {}
    writer = threading.Thread(target=lambda: result.update(
        manifest=packing.pack_dataset(root, out, packing.load_pack_config(config), progress=False)))
    writer.start()
    try:
        assert inside.wait(WAIT_S)
        temporary = sorted(out.glob(".*.tmp"))
        assert temporary
        code = lad_data(["pack", str(root), str(out), "--config", str(config), "--no-progress"])
        assert temporary == sorted(out.glob(".*.tmp"))  # the other writer's files are untouched
    finally:
        release.set()
        writer.join(WAIT_S)
    assert code == 2
    err = one_line_error(capsys)
    assert str(out) in err and "another `lad-data pack`" in err
    assert result["manifest"]["written_clips"] == 2
    report = verify_shards(out, decode=False)
    assert report["ok"], report["problems"]


@pytest.mark.parametrize("outside", ["relative", "absolute"])
def test_a_route_path_outside_the_root_is_refused_unless_allowed(generated, tmp_path, outside, capsys):
    root, route = generated
    src, elsewhere = tmp_path / "data" / "src", tmp_path / "data" / "elsewhere"
    src.mkdir(parents=True)
    shutil.copytree(route.path, elsewhere / route.name)
    target = f"../elsewhere/{route.name}" if outside == "relative" else str(elsewhere / route.name)
    lines = [json.loads(line) for line in (root / NAVIGATION).read_text().splitlines()]
    (src / NAVIGATION).write_text("".join(json.dumps(dict(e, route_path=target)) + "\n" for e in lines))
    code = lad_data(["pack", str(src), str(tmp_path / "out"), "--no-progress"])
    err = one_line_error(capsys)
    assert code == 2 and "--allow-outside-root" in err and f"{NAVIGATION}:1" in err
    assert not (tmp_path / "out").exists()
    assert lad_data(["pack", str(src), str(tmp_path / "out"), "--no-progress", "--allow-outside-root"]) == 0
    assert json.loads((tmp_path / "out" / "manifest.json").read_text())["written_clips"] == len(lines)


def _add(tar: tarfile.TarFile, name: str, data: bytes) -> None:
    info = tarfile.TarInfo(name)
    info.size = len(data)
    tar.addfile(info, io.BytesIO(data))


def test_only_exact_archive_members_are_frames(generated, tmp_path):
    _, route = generated
    folder = FolderRoute(route.path)
    frame, other = "rgb_full/0010.jpg", folder.read("rgb_full/0020.jpg")
    archive = tmp_path / f"{route.name}.tar.zst"
    with open(archive, "wb") as raw, zstandard.ZstdCompressor().stream_writer(raw) as zw:
        with tarfile.open(fileobj=zw, mode="w|") as tar:
            _add(tar, f"{route.name}/{frame}", folder.read(frame))
            _add(tar, "./lidar/0010.npy", folder.read("lidar/0010.npy"))  # no leading route folder is fine
            # Look-alikes after the real member: a backup copy, another route, a nested folder.
            for decoy in (f"backup/{route.name}/{frame}", f"{route.name}_old/{frame}", f"{route.name}/x/{frame}"):
                _add(tar, decoy, other)
    streamed = ArchiveRoute(archive, wanted_members([10]))
    assert streamed.read(frame) == folder.read(frame)
    assert streamed.read("lidar/0010.npy") == folder.read("lidar/0010.npy")
    assert set(streamed.members) == {frame, "lidar/0010.npy"}


@pytest.mark.parametrize("below", [False, True])
def test_packing_into_a_file_is_a_one_line_error(generated, tmp_path, below, capsys):
    root, _ = generated
    blocker = tmp_path / "taken"
    blocker.write_text("not a folder")
    out = blocker / "shards" if below else blocker
    assert lad_data(["pack", str(root), str(out), "--no-progress"]) == 2
    assert "OUT" in one_line_error(capsys)
    assert blocker.read_text() == "not a folder"
