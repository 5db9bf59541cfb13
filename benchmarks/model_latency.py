"""Per-frame latency of the whole model in the closed-loop setting, LAD-Drive vs LMDrive heads on the same backbone.

One agent tick, as ``LADDriveAgent`` runs it: the vision encoder on the newest frame, the Q-Former on the newest
frame (the agent caches the older frames' Q-Former tokens, ``agent.inference.cache_frame_queries``), the Llama over
``[instruction][T × 4 visual tokens]`` (``LADDriveModel.rows``), then the heads of the newest frame — LAD-Drive's
(action decoder + two DDIM updates, ``heads_from_rows``) or LMDrive's regression heads. The backbone is shared, so
both totals are measured in one run with the stages interleaved: total = encode + Q-Former + LLM + heads. The paper
reports 47.04 ms (LAD-Drive) and 40.15 ms (LMDrive) on an L40S GPU: 1.17x, +6.89 ms for the decoder.

    .venv/bin/python benchmarks/model_latency.py --experiment smol   # SmolLM2-135M shape, its 16-frame window, ~2 min
    .venv/bin/python benchmarks/model_latency.py          # paper model, 1 LLM layer, 4 frames (the 7B model is GPU work)
    .venv/bin/python benchmarks/model_latency.py --device cuda --llm-layers 32 --frames 40   # the paper's shape

Default (no ``--experiment``): the paper config with a random LLM of ``--llm-layers`` layers in ``--llm-dtype``
(paper config: float16). ``--experiment smol``: that experiment's model at full size (small encoder, tiny Q-Former
and heads, 30-layer SmolLM2 LLM) and its window (``data.max_frames``); the LLM is the converted folder when
``lad-data smol-llm`` has written it, else a random Llama of the same shape (same cost: the title says which);
``--random-llm`` forces the latter. The encoder, Q-Former and heads run in float32 unless ``--autocast`` (bf16
autocast around the encoder, Q-Former and LLM). The table also gives the decoder-only ratio next to its
Linear-only floor (each side's Linear calls replayed back to back, as in ``decoder_latency.py``). Last line:
``model_latency: R.RRx (target <= 1.17x)``, LAD-Drive's tick over LMDrive's tick.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time
from pathlib import Path

import torch
from decoder_latency import linear_calls, replay, time_pair  # sibling script: its folder is on sys.path
from omegaconf import OmegaConf
from rich.console import Console
from rich.table import Table

from lad_drive.agent.config import load_agent_config
from lad_drive.config import compose
from lad_drive.constants import CAMERA_VIEWS, MAX_CLIP_FRAMES
from lad_drive.data.sensors import CameraSizes
from lad_drive.models import WordTokenizer, build_model
from lad_drive.models.heads import RegressionHeads
from lad_drive.models.inference import prepare_for_inference, resolve_dtype

PAPER_TOTAL_MS, PAPER_LMDRIVE_MS = 47.04, 40.15
PAPER_RATIO = round(PAPER_TOTAL_MS / PAPER_LMDRIVE_MS, 2)  # 1.17
PAPER_LLM_LAYERS = 32
INSTRUCTION = "turn left at the next intersection and then follow the lane until the traffic light"
NO_ENCODER_CKPT = ["model.vision_encoder.checkpoint=null", "model.vision_encoder.require_checkpoint=false"]


def paper_model(args):
    """The paper config with a random LLM of ``--llm-layers`` layers and no encoder checkpoint, on the device."""
    overrides = ["model=paper", "model.llm.source=random", f"model.llm.dtype={args.llm_dtype}",
                 f"model.llm.architecture.num_hidden_layers={args.llm_layers}", *NO_ENCODER_CKPT]
    cfg = compose(overrides)
    tokenizer = WordTokenizer.from_texts([INSTRUCTION], max_length=int(cfg.data.features.max_instruction_tokens))
    with torch.device(args.device):  # random init where the model runs (a 7B init on a CPU takes minutes)
        model = build_model(cfg.model, tokenizer=tokenizer)
    return cfg, model, "random"


def experiment_model(args):
    """``experiment=<name>`` at full size; its pretrained LLM folder when present, else a random Llama of the same
    shape (``model.llm.architecture``) with a word tokenizer. Returns (cfg, model, which LLM)."""
    cfg = compose([f"experiment={args.experiment}", *NO_ENCODER_CKPT])
    llm = cfg.model.llm
    folder = Path(str(llm.path)) if llm.source == "pretrained" and llm.path else None
    use_folder = folder is not None and (folder / "config.json").is_file() and not args.random_llm \
        and args.llm_layers is None and args.llm_dtype is None
    if use_folder:
        model = build_model(cfg.model)
        return cfg, model, f"pretrained folder {folder}"
    overrides = [f"experiment={args.experiment}", *NO_ENCODER_CKPT, "model.llm.source=random",
                 "model.tokenizer.kind=word", f"model.llm.dtype={args.llm_dtype or llm.dtype}"]
    if args.llm_layers is not None:
        overrides.append(f"model.llm.architecture.num_hidden_layers={args.llm_layers}")
    cfg = compose(overrides)
    tokenizer = WordTokenizer.from_texts([INSTRUCTION], max_length=int(cfg.data.features.max_instruction_tokens))
    with torch.device(args.device):
        model = build_model(cfg.model, tokenizer=tokenizer)
    why = "--random-llm" if args.random_llm else "custom layers/dtype" if folder is not None and \
        (folder / "config.json").is_file() else f"no folder at {folder}: `make smol-llm` writes it"
    return cfg, model, f"random Llama of the same shape ({why})"


def image_sizes(cfg, experiment: str | None) -> dict[str, tuple[int, int]]:
    """(H, W) per view: the paper's LMDrive sizes, or an experiment's pack-time crops (data.pack.cameras)."""
    if experiment is None:
        return {v: tuple(hw) for v, hw in compose(["data=lmdrive"]).data.features.image_sizes.items()}
    if cfg.data.features.get("image_sizes"):
        return {v: tuple(hw) for v, hw in cfg.data.features.image_sizes.items()}
    cameras = CameraSizes.from_config(OmegaConf.to_container(cfg.data.pack.cameras, resolve=True))
    return {v: cameras.output_shape(v) for v in CAMERA_VIEWS}


def window_features(cfg, model, frames: int, device: str, sizes) -> dict[str, torch.Tensor]:
    """A batch of one clip with ``frames`` valid frames at the model's input sizes (random values)."""
    g = torch.Generator().manual_seed(0)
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
    parser.add_argument("--experiment", default=None,
                        help="time experiment=NAME's model at full size and window (e.g. smol); default: the paper model")
    parser.add_argument("--random-llm", action="store_true",
                        help="with --experiment: a random Llama of the same shape even when the LLM folder exists")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--llm-layers", type=int, default=None,
                        help=f"Llama layers (paper model: default 1, paper {PAPER_LLM_LAYERS}; --experiment: its own)")
    parser.add_argument("--llm-dtype", default=None,
                        help="paper model: default float16 on cuda, float32 on cpu; --experiment: its config's")
    parser.add_argument("--frames", type=int, default=None,
                        help=f"frames in the window (paper model: default 4, paper {MAX_CLIP_FRAMES}; --experiment: "
                             "its data.max_frames)")
    parser.add_argument("--seconds", type=float, default=75.0, help="timing budget (plus a fifth for the floor)")
    parser.add_argument("--autocast", action="store_true", help="bf16 autocast around encoder, Q-Former and LLM")
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = torch default)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    start = time.perf_counter()
    if args.experiment is None:
        args.llm_layers = 1 if args.llm_layers is None else args.llm_layers
        args.llm_dtype = args.llm_dtype or ("float16" if args.device.startswith("cuda") else "float32")
        cfg, model, llm_source = paper_model(args)
        frames = 4 if args.frames is None else args.frames
    else:
        cfg, model, llm_source = experiment_model(args)
        frames = int(cfg.data.max_frames) if args.frames is None else args.frames
    model.to(args.device).eval()
    regression = RegressionHeads(cfg.model.regression, model.llm.hidden_size).to(args.device).eval()
    # Both sides' heads in the agent's default precision policy (conf/agent/default.yaml: inference), as it drives.
    policy = load_agent_config().inference
    head_dtype = resolve_dtype(str(policy.head_dtype), "agent.inference.head_dtype")
    decoder_dtype = resolve_dtype(str(policy.decoder_dtype), "agent.inference.decoder_dtype")
    prepare_for_inference(model, head_dtype, decoder_dtype, bool(policy.pack_weights))
    prepare_for_inference(regression, head_dtype, head_dtype, bool(policy.pack_weights))
    heads_policy = f"heads {policy.head_dtype}/{policy.decoder_dtype}{', packed' if policy.pack_weights else ''}"
    window = window_features(cfg, model, frames, args.device, image_sizes(cfg, args.experiment))
    build_s = time.perf_counter() - start
    autocast = torch.autocast(args.device.split(":")[0], dtype=torch.bfloat16) if args.autocast \
        else contextlib.nullcontext()
    generator = torch.Generator(device=args.device).manual_seed(0)

    def sync() -> None:
        if args.device.startswith("cuda"):
            torch.cuda.synchronize()

    def tick(older: torch.Tensor) -> dict[str, float]:
        """One agent tick, stage by stage (ms); ``older`` are the buffered frames' cached Q-Former tokens."""
        sync()
        t0 = time.perf_counter()
        newest = newest_frame(window)
        with autocast:
            tokens = model.encode_frames(newest)  # the agent encodes only the newest frame
        sync()
        t1 = time.perf_counter()
        with autocast:  # ... and runs the Q-Former on it alone
            queries = model.frame_queries({**newest, "vision_tokens": tokens.float()})
        sync()
        t2 = time.perf_counter()
        features = {**window, "frame_queries": torch.cat([older, queries.to(older.dtype)], dim=1)}
        with autocast:
            readout, context, ego = model.rows(features)  # the LLM over the whole window
        sync()
        t3 = time.perf_counter()
        generator.manual_seed(0)
        model.heads_from_rows(readout[-1:], context[-1:], ego[-1:], generator)
        sync()
        t4 = time.perf_counter()
        regression(readout[-1:])
        sync()
        t5 = time.perf_counter()
        return {"encode": 1000 * (t1 - t0), "qformer": 1000 * (t2 - t1), "llm": 1000 * (t3 - t2),
                "lad_heads": 1000 * (t4 - t3), "lmdrive_heads": 1000 * (t5 - t4)}

    with torch.inference_mode():
        with autocast:  # the window's older frames, as the agent's buffer holds them
            older_and_newest = model.frame_queries(window)
        older = older_and_newest[:, :-1]
        for _ in range(2):
            tick(older)
        samples: list[dict[str, float]] = []
        deadline = time.perf_counter() + args.seconds
        while time.perf_counter() < deadline or len(samples) < 5:
            samples.append(tick(older))

        # The heads alone: the Linear-only floor (each side's Linear calls replayed back to back, same inputs).
        with autocast:
            readout, context, ego = (part[-1:] for part in model.rows({**window, "frame_queries": older_and_newest}))

        def lad_drive():
            generator.manual_seed(0)
            return model.heads_from_rows(readout, context, ego, generator)

        def lmdrive():
            return regression(readout)

        floor = time_pair(replay(linear_calls(lad_drive, model)), replay(linear_calls(lmdrive, regression)),
                          args.seconds / 5, args.device)

    med = {k: statistics.median(s[k] for s in samples) for k in samples[0]}
    backbone = med["encode"] + med["qformer"] + med["llm"]
    lad_total, lmdrive_total = backbone + med["lad_heads"], backbone + med["lmdrive_heads"]
    ratio = lad_total / lmdrive_total
    layers = model.llm.config.num_hidden_layers
    instruction_tokens = int(window["instruction_mask"].sum())
    if args.experiment is None:
        paper_shape = layers == PAPER_LLM_LAYERS and frames == MAX_CLIP_FRAMES
        shape = f"paper model, {layers}/{PAPER_LLM_LAYERS} LLM layers"
    else:
        paper_shape = False
        shape = f"experiment={args.experiment}, {layers} LLM layers (hidden {model.llm.hidden_size})"
    dtype = str(next(model.llm.parameters()).dtype).replace("torch.", "")
    shape += (f" ({dtype}), {frames} frames + {instruction_tokens} instruction tokens, {args.device}, "
              f"{torch.get_num_threads()} thread(s), {'bf16 autocast' if args.autocast else 'no autocast'}, "
              f"{heads_policy}")
    table = Table(title=f"Per-frame latency of one closed-loop tick: {shape}\nLLM: {llm_source}; {len(samples)} "
                        f"ticks, model built in {build_s:.0f} s")
    for col in ("stage", "median ms", "LAD-Drive", "LMDrive", "paper (L40S)"):
        table.add_column(col, justify="right")
    table.add_row("vision encoder (newest frame)", f"{med['encode']:.2f}", "x", "x", "")
    table.add_row("Q-Former (newest frame)", f"{med['qformer']:.2f}", "x", "x", "")
    table.add_row(f"LLM ({frames}-frame window)", f"{med['llm']:.2f}", "x", "x", "")
    table.add_row("LAD-Drive heads", f"{med['lad_heads']:.2f}", "x", "", "")
    table.add_row("LMDrive heads", f"{med['lmdrive_heads']:.2f}", "", "x", "")
    table.add_section()
    table.add_row("total", "", f"{lad_total:.2f}", f"{lmdrive_total:.2f}", f"{PAPER_TOTAL_MS} / {PAPER_LMDRIVE_MS}")
    table.add_row("tick ratio", "", f"{ratio:.2f}x", "", f"{PAPER_RATIO:.2f}x")
    table.add_row("decoder overhead", "", f"+{lad_total - lmdrive_total:.2f}", "",
                  f"+{PAPER_TOTAL_MS - PAPER_LMDRIVE_MS:.2f}")
    table.add_row("heads only: ratio (Linear-only floor)", "",
                  f"{med['lad_heads'] / med['lmdrive_heads']:.2f}x ({floor[0] / floor[1]:.2f}x)", "", "")
    table.add_row("heads only: Linear-only ms", "", f"{floor[0]:.2f}", f"{floor[1]:.2f}", "")
    Console(width=150).print(table)
    note = "paper shape" if paper_shape else "not the paper's shape: compare the ratio, not the milliseconds"
    print(f"LAD-Drive tick {lad_total:.1f} ms vs LMDrive {lmdrive_total:.1f} ms (paper on an L40S: "
          f"{PAPER_TOTAL_MS} / {PAPER_LMDRIVE_MS} ms; {note})")
    print(f"model_latency: {ratio:.2f}x (target <= {PAPER_RATIO:.2f}x)")


if __name__ == "__main__":
    main()
