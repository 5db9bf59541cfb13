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
import copy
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
from lad_drive.models.inference import prepare_for_inference

TARGET_RATIO = 1.5
F32, BF16 = torch.float32, torch.bfloat16
# precision policy -> (head_dtype, decoder_dtype, pack_weights, bf16 autocast): the agent.inference knobs
# (lad_drive/models/inference.py), applied to both sides alike; the LMDrive heads are per-frame work,
# so decoder_dtype does not concern them.
POLICIES = {
    "fp32": (F32, F32, False, False),            # as trained
    "fp32-packed": (F32, F32, True, False),      # the agent's default (pack_weights: true)
    "modes-bf16": (F32, BF16, True, False),      # decoder_dtype: bfloat16
    "bf16": (BF16, BF16, True, False),           # head_dtype and decoder_dtype: bfloat16
    "bf16-unpacked": (BF16, BF16, False, False),  # bf16 weights reordered at every call
    "bf16-autocast": (F32, F32, False, True),    # as training runs (weights cast at every call)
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


def linear_calls(fn, module: torch.nn.Module) -> list[tuple[torch.nn.Module, torch.Tensor]]:
    """Every Linear module call (with its input) that one ``fn()`` makes inside ``module``."""
    calls, hooks = [], []
    for sub in module.modules():
        if isinstance(sub, torch.nn.Linear):
            hooks.append(sub.register_forward_hook(lambda mod, args, out: calls.append((mod, args[0].clone()))))
    try:
        fn()
    finally:
        for hook in hooks:
            hook.remove()
    return calls


def replay(calls):
    """The same Linear calls back to back: the matmul-only time, without the small ops between them."""
    def run():
        for mod, x in calls:
            mod(x)
    return run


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
    parser.add_argument("--seconds", type=float, default=4.0,
                        help="timing budget per measurement (2 per policy, plus half of it for the Linear-only replay)")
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
        base = build_model(cfg)
    for part in (base.action_decoder, base.diffusion_decoder):
        materialise(part, args.device, std=0.02)
    for name in ("anchors", "to_decoder_frame", "from_decoder_frame"):  # the heads' real (non-meta) buffers
        setattr(base, name, getattr(base, name).to(args.device))
    base.normaliser.to(args.device)
    base.schedule.to(args.device)
    base.eval()
    hidden = base.llm.hidden_size
    base_regression = RegressionHeads(cfg.regression, hidden).to(args.device).eval()
    generator = torch.Generator(device=args.device)

    rows = []
    reference: dict[int, torch.Tensor] = {}
    flops: dict[int, tuple[float, float]] = {}
    for policy in args.precisions:
        head_dtype, decoder_dtype, pack, use_autocast = POLICIES[policy]
        autocast = torch.autocast(args.device, dtype=torch.bfloat16, enabled=use_autocast)
        model, regression = copy.deepcopy(base), copy.deepcopy(base_regression)  # policies change modules in place
        prepare_for_inference(model, head_dtype, decoder_dtype, pack)
        prepare_for_inference(regression, head_dtype, head_dtype, pack)
        for frames in (1, MAX_CLIP_FRAMES):
            readout = torch.randn(frames, hidden, device=args.device, generator=torch.Generator().manual_seed(frames))
            ego = torch.randn(frames, 3, device=args.device, generator=torch.Generator().manual_seed(-frames))

            def lad_drive(readout=readout, ego=ego, model=model):
                generator.manual_seed(0)
                return model.heads_from_rows(readout, readout[:, None], ego, generator)

            def lmdrive(readout=readout, regression=regression):
                return regression(readout)

            with torch.inference_mode(), autocast:
                ours, theirs = time_pair(lad_drive, lmdrive, args.seconds, args.device)
                floor = (None, None)
                if frames == 1:
                    floor = time_pair(replay(linear_calls(lad_drive, model)), replay(linear_calls(lmdrive, regression)),
                                      args.seconds / 2, args.device)
                if frames not in flops:  # counted on the first policy: oneDNN's packed ops are not counted
                    flops[frames] = (gflops(lad_drive), gflops(lmdrive))
                modes = lad_drive()["modes"].float().cpu()  # all modes: the argmax may flip between precisions
            reference.setdefault(frames, modes)  # the first policy (fp32 by default) is the reference
            drift = float((modes - reference[frames]).abs().max())
            rows.append((policy, frames, ours, theirs, floor, flops[frames], drift))
        del model, regression

    table = Table(title=f"Head latency, paper size, {args.device}, {torch.get_num_threads()} thread(s)")
    for col in ("precision", "frames", "LAD-Drive (ms)", "LMDrive (ms)", "ratio", "Linear-only ms (ratio)",
                "GFLOP", f"|Δ modes| vs {args.precisions[0]}"):
        table.add_column(col, justify="right")
    for policy, frames, ours, theirs, floor, (f_ours, f_theirs), drift in rows:
        floor_text = "" if floor[0] is None else f"{floor[0]:.2f} / {floor[1]:.2f} ({floor[0] / floor[1]:.2f}x)"
        table.add_row(policy, str(frames), f"{ours:.2f}", f"{theirs:.2f}", f"{ours / theirs:.2f}x", floor_text,
                      f"{f_ours:.2f}/{f_theirs:.2f}", f"{1000 * drift:.2f} mm")
    one = [r for r in rows if r[1] == 1]
    ours_best, theirs_best = min(one, key=lambda r: r[2]), min(one, key=lambda r: r[3])
    floor_ratio = ours_best[4][0] / theirs_best[4][1]
    table.add_section()
    table.add_row(f"best: {ours_best[0]}/{theirs_best[0]}", "1", f"{ours_best[2]:.2f}", f"{theirs_best[3]:.2f}",
                  f"{ours_best[2] / theirs_best[3]:.2f}x",
                  f"{ours_best[4][0]:.2f} / {theirs_best[4][1]:.2f} ({floor_ratio:.2f}x)", "", "")
    Console(width=170).print(table)
    print("figure: one frame, each side in its fastest precision on this machine (table: every precision); "
          "'Linear-only' replays just that side's Linear calls — the ratio no overhead cut can go below")
    print(f"decoder_latency: {ours_best[2] / theirs_best[3]:.2f}x (target <= {TARGET_RATIO}x)")


if __name__ == "__main__":
    main()
