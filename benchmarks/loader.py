"""Loader throughput: clip shards through ``read_clips`` vs an LMDrive-style per-file route-folder reader.

Both produce the same model-ready arrays per clip (five camera views at the paper's input sizes, merged ego-frame
LiDAR, ego-frame waypoints); the per-file reader decodes every 800x2400 ``rgb_full`` JPEG, crops/resizes it and
merges ``lidar[t]`` + ``lidar_odd[t-1]`` on the fly, as LMDrive's training loader does.

    .venv/bin/python benchmarks/loader.py                # ~2 minutes on 2 CPU cores
    .venv/bin/python benchmarks/loader.py --routes 1 --seconds 5
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from data_tools.packing import load_pack_config, pack_dataset
from data_tools.testgen import generate_routes
from lad_drive.constants import WAYPOINT_FRAME_OFFSETS
from lad_drive.data import read_clips
from lad_drive.data.frames import gps_to_ego
from lad_drive.data.sensors import CameraSizes, merge_lidar, prepare_rgb_full

TARGET = 5.0


def per_file_clip(route_dir: Path, frame_ids: list[int], sizes: CameraSizes) -> dict:
    """One clip the LMDrive way: per-frame JSON, full-size JPEG decode + crop, two LiDAR files per frame."""
    n = len(list((route_dir / "measurements_full").iterdir()))
    views = {v: [] for v in ("front", "left", "right", "rear", "center")}
    lidar, waypoints = [], []
    for t in frame_ids:
        m = json.loads((route_dir / "measurements_full" / f"{t:04d}.json").read_text())
        futures = []
        for k in WAYPOINT_FRAME_OFFSETS:
            f = json.loads((route_dir / "measurements_full" / f"{min(t + k, n - 1):04d}.json").read_text())
            futures.append([f["gps_x"], f["gps_y"]])
        waypoints.append(gps_to_ego(np.array(futures), np.array([m["gps_x"], m["gps_y"]]), m["theta"]))
        image = cv2.cvtColor(cv2.imread(str(route_dir / "rgb_full" / f"{t:04d}.jpg")), cv2.COLOR_BGR2RGB)
        for view, array in prepare_rgb_full(image, sizes).items():
            views[view].append(array)
        odd = np.load(route_dir / "lidar_odd" / f"{t - 1:04d}.npy") if t > 0 else None
        lidar.append(merge_lidar(np.load(route_dir / "lidar" / f"{t:04d}.npy"), odd))
    out = {f"rgb_{v}": np.stack(a) for v, a in views.items()}
    out.update(lidar=lidar, waypoints=np.stack(waypoints).astype(np.float32))
    return out


def timed(fn, seconds: float) -> tuple[int, float]:
    """Run ``fn`` (one pass over all clips, returns clip count) until ``seconds`` elapsed; (clips, seconds)."""
    clips, t0 = 0, time.perf_counter()
    while True:
        clips += fn()
        elapsed = time.perf_counter() - t0
        if elapsed >= seconds:
            return clips, elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--routes", type=int, default=2, help="generated 800x600 routes (default 2)")
    parser.add_argument("--seconds", type=float, default=20.0, help="timing budget per reader (default 20)")
    parser.add_argument("--workdir", default=None, help="keep data here (default: a temporary folder)")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.workdir or tmp)
        src, shards = work / "routes", work / "shards"
        if not (src / "navigation_instruction_list.txt").is_file():
            print(f"generating {args.routes} LMDrive-layout routes (800x600 views, 15k LiDAR points per half sweep)")
            generate_routes(src, args.routes, seed=0, lidar_points=15000)
        cfg = load_pack_config("default")
        pack_dataset(src, shards, cfg, workers=1, progress=False)
        urls = sorted(str(p) for p in shards.glob("*.tar"))
        metas = [(c["route"], c["frame_ids"]) for c in read_clips(urls, decode=False)]
        sizes = CameraSizes.from_config(cfg["cameras"])
        frames = sum(len(f) for _, f in metas)

        def shard_pass() -> int:
            return sum(1 for _ in read_clips(urls))

        def folder_pass() -> int:
            for route, frame_ids in metas:
                per_file_clip(src / route, frame_ids, sizes)
            return len(metas)

        # Same arrays from both readers (images differ only by the pack-time JPEG re-encode).
        ref = next(read_clips(urls))
        other = per_file_clip(src / ref["route"], ref["frame_ids"], sizes)
        assert other["rgb_front"].shape == ref["rgb_front"].shape
        assert np.abs(other["waypoints"] - ref["waypoints"]).max() < 1e-3
        image_diff = np.abs(other["rgb_front"].astype(int) - ref["rgb_front"].astype(int)).mean()

        shard_clips, shard_s = timed(shard_pass, args.seconds)
        folder_clips, folder_s = timed(folder_pass, args.seconds)
    shard_rate, folder_rate = shard_clips / shard_s, folder_clips / folder_s
    avg_frames = frames / max(1, len(metas))
    print(f"{len(metas)} clips, {avg_frames:.1f} frames per clip; mean |Δ pixel| front view {image_diff:.2f}")
    print(f"{'reader':<28}{'clips/s':>10}{'frames/s':>10}")
    print(f"{'read_clips (shards)':<28}{shard_rate:>10.2f}{shard_rate * avg_frames:>10.1f}")
    print(f"{'per-file route folder':<28}{folder_rate:>10.2f}{folder_rate * avg_frames:>10.1f}")
    print(f"loader: {shard_rate / folder_rate:.1f}x (target >= {TARGET:.0f}x)")


if __name__ == "__main__":
    main()
