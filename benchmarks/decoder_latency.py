"""Latency of LAD-Drive's heads (action decoder + 2-step truncated diffusion) vs LMDrive's regression heads.

Both run at paper size (4096-d LLM state, d = 512, 20 anchors) on the same machine, in one run, for one frame (the
closed-loop case) and for a 40-frame clip (training/open-loop). The heads are materialised from a ``meta``-device
build of the paper config, so the timed code is exactly ``LADDriveModel.heads_from_rows``.

    .venv/bin/python benchmarks/decoder_latency.py             # ~2 minutes on a CPU
    .venv/bin/python benchmarks/decoder_latency.py --seconds 3 # quick look
    .venv/bin/python benchmarks/decoder_latency.py --device cuda --threads 0

Last line: ``decoder_latency: RATIO (target <= 1.5x)`` = one-frame LAD-Drive heads / LMDrive heads.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from rich.console import Console
from rich.table import Table
from torch.utils.flop_counter import FlopCounterMode

from lad_drive.config import compose
from lad_drive.constants import MAX_CLIP_FRAMES
from lad_drive.models import build_model
from lad_drive.models.heads import RegressionHeads

TARGET_RATIO = 1.5


def materialise(module: torch.nn.Module, device: str, std: float) -> None:
    """Give a meta-built module real random weights (values do not change the latency)."""
    module.to_empty(device=device)
    with torch.no_grad():
        for p in module.parameters():
            p.normal_(0.0, std)


def _call_ms(fn, device: str) -> float:
    if device == "cuda":
        torch.cuda.synchronize()
    start = time.perf_counter()
    fn()
    if device == "cuda":
        torch.cuda.synchronize()
    return 1000 * (time.perf_counter() - start)


def gflops(fn) -> float:
    """Floating-point operations of one call (matmuls), load-independent context for the timings."""
    counter = FlopCounterMode(display=False)
    with counter:
        fn()
    return counter.get_total_flops() / 1e9


def time_pair(fn_a, fn_b, seconds: float, device: str) -> tuple[float, float]:
    """Median milliseconds of two functions, calls interleaved so load changes on a shared machine hit both."""
    for _ in range(3):
        fn_a()
        fn_b()
    a, b = [], []
    deadline = time.perf_counter() + seconds
    while time.perf_counter() < deadline or len(a) < 5:
        a.append(_call_ms(fn_a, device))
        b.append(_call_ms(fn_b, device))
    return statistics.median(a), statistics.median(b)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=25.0, help="timing budget per measurement (4 of them)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--precisions", nargs="+", default=["bf16-autocast", "bf16", "fp32"],
                        choices=["fp32", "bf16", "bf16-autocast"],
                        help="fp32, bf16 weights (cast once) and/or bf16 autocast (as training runs); "
                             "the last one gives the figure")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch CPU threads (1: fair and stable on a shared machine; 0 = torch default)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    cfg = compose(["model=paper"]).model
    with torch.device("meta"):
        model = build_model(cfg)
    for part in (model.action_decoder, model.diffusion_decoder):
        materialise(part, args.device, std=0.02)
    for name in ("anchors", "to_decoder_frame", "from_decoder_frame"):  # the heads' real (non-meta) buffers
        setattr(model, name, getattr(model, name).to(args.device))
    model.normaliser.to(args.device)
    model.schedule.to(args.device)
    model.eval()
    hidden = model.llm.hidden_size
    regression = RegressionHeads(cfg.regression, hidden).to(args.device).eval()
    generator = torch.Generator(device=args.device)

    rows = []
    heads = (model.action_decoder, model.diffusion_decoder, regression)
    for precision in args.precisions:
        autocast = torch.autocast(args.device, dtype=torch.bfloat16, enabled=precision == "bf16-autocast")
        weight_dtype = torch.bfloat16 if precision == "bf16" else torch.float32
        for module in heads:
            module.to(weight_dtype)
        for frames in (1, MAX_CLIP_FRAMES):
            readout = torch.randn(frames, hidden, device=args.device, dtype=weight_dtype)
            ego = torch.randn(frames, 3, device=args.device)

            def lad_drive(readout=readout, ego=ego):
                generator.manual_seed(0)
                return model.heads_from_rows(readout, readout[:, None], ego, generator)

            def lmdrive(readout=readout):
                return regression(readout)

            with torch.inference_mode(), autocast:
                ours, theirs = time_pair(lad_drive, lmdrive, args.seconds, args.device)
                flops = (gflops(lad_drive), gflops(lmdrive))
            rows.append((precision, frames, ours, theirs, flops))

    table = Table(title=f"Head latency, paper size, {args.device}, {torch.get_num_threads()} thread(s)")
    for col in ("precision", "frames", "LAD-Drive heads (ms)", "LMDrive heads (ms)", "ratio", "GFLOP ours / LMDrive"):
        table.add_column(col, justify="right")
    for precision, frames, ours, theirs, (f_ours, f_theirs) in rows:
        table.add_row(precision, str(frames), f"{ours:.2f}", f"{theirs:.2f}", f"{ours / theirs:.2f}x",
                      f"{f_ours:.2f} / {f_theirs:.2f}")
    Console().print(table)
    figure = next(r for r in reversed(rows) if r[1] == 1)
    print(f"decoder_latency: {figure[2] / figure[3]:.2f}x (target <= {TARGET_RATIO}x)")


if __name__ == "__main__":
    main()
