"""Per-frame latency of the whole paper-shaped model in the closed-loop setting, LAD-Drive vs LMDrive heads.

One agent tick at paper shape with random weights: the LMDrive vision encoder on the newest frame, then the
BERT-base Q-Former on every frame of the window and the LLaVA-7B-shaped Llama over ``[instruction][T × 4 visual
tokens]`` (``LADDriveModel.rows``), then the heads of the newest frame — LAD-Drive's (action decoder + two DDIM
updates, ``heads_from_rows``) or LMDrive's regression heads. The backbone is shared, so both totals are measured
in one run with the stages interleaved: total = encode + backbone + heads. The paper reports 47.04 ms (LAD-Drive)
and 40.15 ms (LMDrive) on an L40S GPU, +6.89 ms for the decoder.

    .venv/bin/python benchmarks/model_latency.py          # CPU: 1 LLM layer, 4 frames (the 7B model is GPU work), ~2 min
    .venv/bin/python benchmarks/model_latency.py --device cuda --llm-layers 32 --frames 40   # the paper's shape

The LLM is built with random weights in ``--llm-dtype`` (paper config: float16); the encoder, Q-Former and heads
run in float32 unless ``--autocast`` (bf16 autocast around the encoder, Q-Former and LLM). Last line:
``model_latency: TOTAL ms (target <= 47.04 ms ...)``, LAD-Drive's per-frame total and the shape it was measured at.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time

import torch
from rich.console import Console
from rich.table import Table

from lad_drive.config import compose
from lad_drive.constants import CAMERA_VIEWS, MAX_CLIP_FRAMES
from lad_drive.models import WordTokenizer, build_model
from lad_drive.models.heads import RegressionHeads

PAPER_TOTAL_MS, PAPER_LMDRIVE_MS = 47.04, 40.15
PAPER_LLM_LAYERS = 32
INSTRUCTION = "turn left at the next intersection and then follow the lane until the traffic light"


def paper_model(args):
    """The paper config with a random LLM of ``--llm-layers`` layers and no encoder checkpoint, on the device."""
    overrides = ["model=paper", "model.llm.source=random", f"model.llm.dtype={args.llm_dtype}",
                 f"model.llm.architecture.num_hidden_layers={args.llm_layers}",
                 "model.vision_encoder.checkpoint=null", "model.vision_encoder.require_checkpoint=false"]
    cfg = compose(overrides)
    tokenizer = WordTokenizer.from_texts([INSTRUCTION], max_length=int(cfg.data.features.max_instruction_tokens))
    with torch.device(args.device):  # random init where the model runs (a 7B init on a CPU takes minutes)
        model = build_model(cfg.model, tokenizer=tokenizer)
    model.to(args.device).eval()
    regression = RegressionHeads(cfg.model.regression, model.llm.hidden_size).to(args.device).eval()
    return cfg, model, regression


def window_features(cfg, model, frames: int, device: str) -> dict[str, torch.Tensor]:
    """A batch of one clip with ``frames`` valid frames at the paper's input sizes (random values)."""
    g = torch.Generator().manual_seed(0)
    sizes = compose(["data=lmdrive"]).data.features.image_sizes
    features = {f"rgb_{v}": torch.randn(1, frames, 3, *sizes[v], generator=g) for v in CAMERA_VIEWS}
    points = int(cfg.data.features.lidar_max_points)
    ids, mask = model.tokenizer.encode_batch([INSTRUCTION])
    features.update(
        lidar=torch.randn(1, frames, points, 4, generator=g) * 10,
        lidar_num_points=torch.full((1, frames), points),
        ego_status=torch.randn(1, frames, 3, generator=g),
        target_point=torch.randn(1, frames, 2, generator=g),
        frame_mask=torch.ones(1, frames, dtype=torch.bool),
        instruction_ids=ids,
        instruction_mask=mask,
    )
    return {k: v.to(device) for k, v in features.items()}


def newest_frame(features: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v if k.startswith("instruction") else v[:, -1:] for k, v in features.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--llm-layers", type=int, default=1, help=f"Llama layers (paper: {PAPER_LLM_LAYERS})")
    parser.add_argument("--llm-dtype", default=None, help="default: float16 on cuda, float32 on cpu")
    parser.add_argument("--frames", type=int, default=4, help=f"frames in the window (paper: {MAX_CLIP_FRAMES})")
    parser.add_argument("--seconds", type=float, default=75.0, help="timing budget")
    parser.add_argument("--autocast", action="store_true", help="bf16 autocast around encoder, Q-Former and LLM")
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = torch default)")
    args = parser.parse_args()
    args.llm_dtype = args.llm_dtype or ("float16" if args.device.startswith("cuda") else "float32")
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    start = time.perf_counter()
    cfg, model, regression = paper_model(args)
    window = window_features(cfg, model, args.frames, args.device)
    build_s = time.perf_counter() - start
    autocast = torch.autocast(args.device.split(":")[0], dtype=torch.bfloat16) if args.autocast \
        else contextlib.nullcontext()
    generator = torch.Generator(device=args.device).manual_seed(0)

    def sync() -> None:
        if args.device.startswith("cuda"):
            torch.cuda.synchronize()

    def tick(older_tokens: torch.Tensor) -> dict[str, float]:
        """One agent tick, stage by stage (ms); ``older_tokens`` are the buffered frames' vision tokens."""
        sync()
        t0 = time.perf_counter()
        with autocast:
            tokens = model.encode_frames(newest_frame(window))  # the agent encodes only the newest frame
        sync()
        t1 = time.perf_counter()
        features = {**window, "vision_tokens": torch.cat([older_tokens, tokens.to(older_tokens.dtype)], dim=1)}
        with autocast:
            readout, context, ego = model.rows(features)
        sync()
        t2 = time.perf_counter()
        generator.manual_seed(0)
        model.heads_from_rows(readout[-1:], context[-1:], ego[-1:], generator)
        sync()
        t3 = time.perf_counter()
        regression(readout[-1:])
        sync()
        t4 = time.perf_counter()
        return {"encode": 1000 * (t1 - t0), "backbone": 1000 * (t2 - t1), "lad_heads": 1000 * (t3 - t2),
                "lmdrive_heads": 1000 * (t4 - t3)}

    with torch.inference_mode():
        with autocast:  # the window's older frames, as the agent's buffer holds them
            older = model.encode_frames(window)[:, :-1]
        for _ in range(2):
            tick(older)
        samples: list[dict[str, float]] = []
        deadline = time.perf_counter() + args.seconds
        while time.perf_counter() < deadline or len(samples) < 5:
            samples.append(tick(older))

    med = {k: statistics.median(s[k] for s in samples) for k in samples[0]}
    lad_total = med["encode"] + med["backbone"] + med["lad_heads"]
    lmdrive_total = med["encode"] + med["backbone"] + med["lmdrive_heads"]
    paper_shape = args.llm_layers == PAPER_LLM_LAYERS and args.frames == MAX_CLIP_FRAMES
    shape = (f"{args.device}, {args.llm_layers}/{PAPER_LLM_LAYERS} LLM layers ({args.llm_dtype}), "
             f"{args.frames} frames, {'bf16 autocast' if args.autocast else 'no autocast'}")
    table = Table(title=f"Per-frame latency, {shape}; {len(samples)} ticks, model built in {build_s:.0f} s")
    for col in ("stage", "median ms", "LAD-Drive", "LMDrive", "paper (L40S)"):
        table.add_column(col, justify="right")
    table.add_row("vision encoder (newest frame)", f"{med['encode']:.2f}", "x", "x", "")
    table.add_row("Q-Former + LLM (window)", f"{med['backbone']:.2f}", "x", "x", "")
    table.add_row("LAD-Drive heads", f"{med['lad_heads']:.2f}", "x", "", "")
    table.add_row("LMDrive heads", f"{med['lmdrive_heads']:.2f}", "", "x", "")
    table.add_section()
    table.add_row("total", "", f"{lad_total:.2f}", f"{lmdrive_total:.2f}", f"{PAPER_TOTAL_MS} / {PAPER_LMDRIVE_MS}")
    table.add_row("decoder overhead", "", f"+{lad_total - lmdrive_total:.2f}", "",
                  f"+{PAPER_TOTAL_MS - PAPER_LMDRIVE_MS:.2f}")
    Console(width=150).print(table)
    note = "paper shape" if paper_shape else "reduced shape: not comparable with the paper's figure"
    print(f"model_latency: {lad_total:.1f} ms (target <= {PAPER_TOTAL_MS} ms, the paper on an L40S; {note})")


if __name__ == "__main__":
    main()
