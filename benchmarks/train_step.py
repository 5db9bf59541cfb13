"""`make train`'s training step under bf16 autocast with oneDNN's default kernel cache and with the pipeline's
(``onednn_primitive_cache``), and in float32, side by side; then the pipeline's bf16 step with the speed
knob that changes its numbers (``optim.fused``: torch's one-kernel AdamW; docs/results.md §22).

The step is the embedded default's (``experiment=tiny``): batches of 4 clips × up to 16 frames of cached vision
tokens (the frozen encoder's output, as the feature cache feeds training), ``training_loss`` + backward + AdamW, at
the pipeline's two threads. As in training, the batches differ in shape — windows of every length, instructions of
every length — and bf16 autocast runs its GEMMs through oneDNN, which compiles one kernel per shape and keeps
``ONEDNN_PRIMITIVE_CACHE_CAPACITY`` of them (default 1024): too few for a training run's shapes, so the default
recompiles. oneDNN reads the variable once per process, so each setting runs in its own process, over the same
batches; the first pass over them is a warm-up. docs/results.md §21.

    .venv/bin/python benchmarks/train_step.py               # ~2 minutes on 2 CPU cores
    .venv/bin/python benchmarks/train_step.py --batches 20 --passes 2 --no-knobs

On a CPU without native bf16 (no ``avx512_bf16`` / ``amx_bf16``: ``lad_cpu_precision`` picks float32 and `make
train` never runs bf16) autocast emulates bf16 at ~5x float32's step time, so the bf16 rows there run
``--slow-bf16-batches`` batches over two passes and the knob row is left out, unless ``--batches``/``--passes``
are given: the full default took ~10 minutes on a 2-core AVX2 EPYC at 2.0 GHz.

Last line: ``train_step: R.RRx (target >= 1.10x)``, the bf16 step with oneDNN's default cache over the step with
the pipeline's.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch
from rich.console import Console
from rich.table import Table

from lad_drive.config import compose, cpu_precision
from lad_drive.constants import CAMERA_VIEWS, ROAD_BEV_CELLS
from lad_drive.data.sensors import CameraSizes
from lad_drive.models import WordTokenizer, build_model
from lad_drive.pipeline import ONEDNN_CACHE_VARIABLE
from lad_drive.training.optim import build_optimizer, parameter_groups

WORDS = "turn left right at the next intersection then follow lane go straight change lanes to until light".split()
TARGET = 1.10
DEFAULT_CACHE = 1024  # oneDNN's own


def varied_batches(model, cfg, count: int, seed: int = 0) -> list[tuple[dict, dict]]:
    """``count`` training batches as the feature cache delivers them, each clip with its own window length and
    instruction: vision tokens from the (frozen) encoder, C2 targets."""
    g = torch.Generator().manual_seed(seed)
    batch, frames = int(cfg.data.batch_size), int(cfg.data.max_frames)
    sizes = CameraSizes.from_config(cfg.data.pack.cameras)
    points = int(cfg.data.features.lidar_max_points)
    out = []
    for _ in range(count):
        lengths = torch.randint(1, frames + 1, (batch,), generator=g)
        mask = torch.arange(frames)[None] < lengths[:, None]
        texts = [" ".join(WORDS[int(i)] for i in torch.randint(0, len(WORDS), (int(n),), generator=g))
                 for n in torch.randint(4, 15, (batch,), generator=g)]
        ids, text_mask = model.tokenizer.encode_batch(texts)
        raw = {f"rgb_{v}": torch.randn(batch, frames, 3, *sizes.output_shape(v), generator=g) for v in CAMERA_VIEWS}
        raw.update(lidar=torch.randn(batch, frames, points, 4, generator=g) * 10,
                   lidar_num_points=torch.full((batch, frames), points), frame_mask=mask,
                   ego_status=torch.rand(batch, frames, 3, generator=g) * 5,
                   target_point=torch.randn(batch, frames, 2, generator=g) * 20)
        with torch.no_grad():
            tokens = model.encode_frames(raw)
        features = dict(vision_tokens=tokens, instruction_ids=ids, instruction_mask=text_mask,
                        **{k: raw[k] for k in ("ego_status", "target_point", "frame_mask")})
        targets = dict(
            waypoints=torch.cumsum(torch.rand(batch, frames, 5, 2, generator=g) * 2, dim=2),
            waypoint_mask=mask[:, :, None].expand(batch, frames, 5).clone(),
            lateral_action=torch.randint(0, 6, (batch, frames), generator=g),
            longitudinal_action=torch.randint(0, 4, (batch, frames), generator=g),
            end_flag=torch.zeros(batch, frames, dtype=torch.long),
            heading_offset=torch.randn(batch, frames, generator=g) * 0.1,
            road_bev=(torch.rand(batch, frames, ROAD_BEV_CELLS, ROAD_BEV_CELLS, generator=g) > 0.5).float(),
        )
        out.append((features, targets))
    return out


KNOBS = {"": (), "fused": ("optim.fused=true",)}


def measure(precision: str, batches: int, passes: int, threads: int, knobs: str = "") -> dict:
    """In this process: ms per step of each pass over the same ``batches`` varied batches at ``precision``, with
    the config overrides of ``KNOBS[knobs]``."""
    torch.set_num_threads(threads)
    cfg = compose(["experiment=tiny", *KNOBS[knobs]])
    torch.manual_seed(0)
    model = build_model(cfg.model, tokenizer=WordTokenizer.from_texts([" ".join(WORDS)], max_length=32))
    model.train()
    data = varied_batches(model, cfg, batches)
    optimizer = build_optimizer(parameter_groups(model, float(cfg.optim.weight_decay)), cfg.optim)
    per_pass = []
    for _ in range(passes):
        t0 = time.perf_counter()
        for features, targets in data:
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16-mixed"):
                loss = model.training_loss(features, targets, 1.0)["loss"]
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
        per_pass.append(1000 * (time.perf_counter() - t0) / len(data))
    return {"per_pass_ms": per_pass}


def in_subprocess(precision: str, cache: int, knobs: str, args) -> dict:
    env = {**os.environ, ONEDNN_CACHE_VARIABLE: str(cache)}
    cmd = [sys.executable, __file__, "--worker", precision, "--batches", str(args.batches), "--passes",
           str(args.passes), "--threads", str(args.threads), "--knobs", knobs]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=int, default=None, help="distinct batches per pass (default 40)")
    parser.add_argument("--passes", type=int, default=None, help="passes over them; the first is a warm-up (default 3)")
    parser.add_argument("--slow-bf16-batches", type=int, default=8,
                        help="bf16 rows' batches where the CPU has no native bf16 (default 8, over two passes)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default 2, as make train)")
    parser.add_argument("--no-knobs", action="store_true", help="skip the row of the speed knob (~20 s)")
    parser.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--knobs", default="", choices=list(KNOBS), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(measure(args.worker, args.batches, args.passes, args.threads, args.knobs)))
        return
    native_bf16 = cpu_precision() == "bf16-mixed"
    explicit = args.batches is not None or args.passes is not None
    args.batches, args.passes = args.batches or 40, args.passes or 3
    bf16_args = args if native_bf16 or explicit else argparse.Namespace(
        **{**vars(args), "batches": min(args.batches, args.slow_bf16_batches), "passes": min(args.passes, 2)})
    pipeline_cache = int(compose([]).onednn_primitive_cache)
    settings = [("32-true", pipeline_cache, ""), ("bf16-mixed", DEFAULT_CACHE, ""), ("bf16-mixed", pipeline_cache, "")]
    if not args.no_knobs and (native_bf16 or explicit):
        settings += [("bf16-mixed", pipeline_cache, k) for k in KNOBS if k]
    rows = {s: in_subprocess(*s, args if s[0] == "32-true" else bf16_args) for s in settings}
    steady = {s: statistics.median(r["per_pass_ms"][1:] or r["per_pass_ms"]) for s, r in rows.items()}
    flags = sorted(set(Path("/proc/cpuinfo").read_text(errors="replace").split()) & {"amx_bf16", "avx512_bf16"})
    shape = f"{args.batches} batches of varied shape × {args.passes} passes"
    if bf16_args is not args:
        shape += f" (bf16 rows: {bf16_args.batches} × {bf16_args.passes}, emulated bf16)"
    table = Table(title=f"tiny training step, {shape}, {args.threads} threads (CPU bf16 flags: "
                        f"{', '.join(flags) or 'none'}; lad_cpu_precision picks {cpu_precision()})")
    for column in ("precision", "oneDNN cache", "knobs", "ms/step, 1st pass", "ms/step, later"):
        table.add_column(column)
    for (precision, cache, knobs), r in rows.items():
        table.add_row(precision, str(cache), knobs or "-", f"{r['per_pass_ms'][0]:.1f}",
                      f"{steady[(precision, cache, knobs)]:.1f}")
    Console().print(table)
    ratio = steady[("bf16-mixed", DEFAULT_CACHE, "")] / steady[("bf16-mixed", pipeline_cache, "")]
    print(f"train_step: {ratio:.2f}x (target >= {TARGET:.2f}x)")


if __name__ == "__main__":
    main()
