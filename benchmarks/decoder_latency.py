"""Latency of LAD-Drive's heads (action decoder + 2-step truncated diffusion) vs LMDrive's regression heads.

Both run at paper size (4096-d LLM state, d = 512, 20 anchors) on the same machine, in one run, for one frame (the
closed-loop case) and for a 40-frame clip (training/open-loop). The heads are materialised from a ``meta``-device
build of the paper config, so the timed code is exactly ``LADDriveModel.heads_from_rows``.

    .venv/bin/python benchmarks/decoder_latency.py             # ~2 minutes on a CPU
    .venv/bin/python benchmarks/decoder_latency.py --seconds 3 # quick look
    .venv/bin/python benchmarks/decoder_latency.py --device cuda --threads 0

Last line: ``decoder_latency: RATIO (target <= 1.5x)`` = one-frame LAD-Drive heads / LMDrive heads, each side in
its fastest precision policy on this machine (the table shows every policy, and how far each moves the trajectory
from fp32).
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
F32, BF16 = torch.float32, torch.bfloat16
# precision policy -> (action decoder weights, diffusion decoder weights, LMDrive heads weights, bf16 autocast)
POLICIES = {
    "fp32": (F32, F32, F32, False),
    "bf16": (BF16, BF16, BF16, False),           # every head's weights cast once
    "bf16-autocast": (F32, F32, F32, True),      # as training runs (weights cast at every call)
    # The deployment knob agent.inference.decoder_dtype: the per-mode GEMMs (20 anchors) run in bf16, the
    # memory-bound 4096-d mat-vecs stay fp32 (bf16 mat-vecs are not faster on CPUs without AMX).
    "decoder-bf16": (F32, BF16, F32, False),
}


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
    parser.add_argument("--seconds", type=float, default=12.0, help="timing budget per measurement (2 per policy)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--precisions", nargs="+", default=list(POLICIES), choices=list(POLICIES),
                        help="precision policies to time (see POLICIES); the first is the accuracy reference")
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
    reference: dict[int, torch.Tensor] = {}
    for policy in args.precisions:
        action_dtype, decoder_dtype, regression_dtype, use_autocast = POLICIES[policy]
        autocast = torch.autocast(args.device, dtype=torch.bfloat16, enabled=use_autocast)
        model.action_decoder.to(action_dtype)
        model.diffusion_decoder.to(decoder_dtype)
        regression.to(regression_dtype)
        for frames in (1, MAX_CLIP_FRAMES):
            readout = torch.randn(frames, hidden, device=args.device, generator=torch.Generator().manual_seed(frames))
            ego = torch.randn(frames, 3, device=args.device, generator=torch.Generator().manual_seed(-frames))

            def lad_drive(readout=readout.to(action_dtype), ego=ego):
                generator.manual_seed(0)
                return model.heads_from_rows(readout, readout[:, None], ego, generator)

            def lmdrive(readout=readout.to(regression_dtype)):
                return regression(readout)

            with torch.inference_mode(), autocast:
                ours, theirs = time_pair(lad_drive, lmdrive, args.seconds, args.device)
                flops = (gflops(lad_drive), gflops(lmdrive))
                modes = lad_drive()["modes"].float().cpu()  # all modes: the argmax may flip between precisions
            reference.setdefault(frames, modes)  # the first policy (fp32 by default) is the reference
            drift = float((modes - reference[frames]).abs().max())
            rows.append((policy, frames, ours, theirs, flops, drift))

    table = Table(title=f"Head latency, paper size, {args.device}, {torch.get_num_threads()} thread(s)")
    for col in ("precision", "frames", "LAD-Drive (ms)", "LMDrive (ms)", "ratio", "GFLOP", f"|Δ modes| vs {args.precisions[0]}"):
        table.add_column(col, justify="right")
    for policy, frames, ours, theirs, (f_ours, f_theirs), drift in rows:
        table.add_row(policy, str(frames), f"{ours:.2f}", f"{theirs:.2f}", f"{ours / theirs:.2f}x",
                      f"{f_ours:.2f}/{f_theirs:.2f}", f"{drift:.3f} m")
    one = [r for r in rows if r[1] == 1]
    ours_best, theirs_best = min(one, key=lambda r: r[2]), min(one, key=lambda r: r[3])
    table.add_section()
    table.add_row(f"best: {ours_best[0]}/{theirs_best[0]}", "1", f"{ours_best[2]:.2f}",
                  f"{theirs_best[3]:.2f}", f"{ours_best[2] / theirs_best[3]:.2f}x", "", "")
    Console().print(table)
    print("figure: one frame, each side in its fastest precision on this machine (table: every precision)")
    print(f"decoder_latency: {ours_best[2] / theirs_best[3]:.2f}x (target <= {TARGET_RATIO}x)")


if __name__ == "__main__":
    main()
