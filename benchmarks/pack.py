"""Pack throughput with 1 vs 2 worker processes on the same generated routes (paper-size 800x600 views).

    .venv/bin/python benchmarks/pack.py               # ~2 minutes on 2 CPU cores
    .venv/bin/python benchmarks/pack.py --routes 4
"""

from __future__ import annotations

import argparse
import resource
import shutil
import tempfile
import time
from pathlib import Path

from data_tools.packing import load_pack_config, pack_dataset
from data_tools.testgen import generate_routes

TARGET = 1.7


def _cpu_seconds() -> float:
    """CPU time of this process plus its finished children (the pool workers)."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--routes", type=int, default=6, help="generated routes (default 6)")
    parser.add_argument("--workdir", default=None, help="keep data here (default: a temporary folder)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.workdir or tmp)
        src = work / "routes"
        if not (src / "navigation_instruction_list.txt").is_file():
            print(f"generating {args.routes} LMDrive-layout routes (800x600 views, 15k LiDAR points per half sweep)")
            generate_routes(src, args.routes, seed=0, lidar_points=15000)
        # Two clips per shard: enough shards to keep two workers busy to the end.
        cfg = load_pack_config("default", {"shards": {"clips_per_shard": 2}})
        rows = []
        for workers in (1, 2):
            out = work / f"shards_w{workers}"
            shutil.rmtree(out, ignore_errors=True)
            cpu0 = _cpu_seconds()
            t0 = time.perf_counter()
            manifest = pack_dataset(src, out, cfg, workers=workers, progress=False)
            seconds = time.perf_counter() - t0
            cpu = _cpu_seconds() - cpu0
            frames = sum(s["frames"] for s in manifest["shards"])
            rows.append((workers, manifest["written_clips"], frames, seconds, cpu,
                         [s["sha256"] for s in manifest["shards"]]))
    assert rows[0][5] == rows[1][5], "1 and 2 workers must write identical shards"
    print(f"{'workers':>8}{'clips':>7}{'frames':>8}{'seconds':>9}{'frames/s':>10}{'cpu s':>8}{'cores used':>11}")
    for workers, clips, frames, seconds, cpu, _ in rows:
        print(f"{workers:>8}{clips:>7}{frames:>8}{seconds:>9.2f}{frames / seconds:>10.1f}{cpu:>8.1f}{cpu / seconds:>11.2f}")
    print("shards byte-identical between 1 and 2 workers: yes")
    print("'cores used' < workers means other load held the CPUs: the ratio below then understates the speed-up")
    print(f"pack: {rows[0][3] / rows[1][3]:.2f}x (target >= {TARGET}x)")


if __name__ == "__main__":
    main()
