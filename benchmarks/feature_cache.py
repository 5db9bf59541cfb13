"""Finetuning step time on feature shards (`lad-data cache-features`) vs the live frozen encoder, same config.

Builds a small embedded dataset in a temporary folder (data tools' route generator → pack → anchors), caches the
encoder tokens, then times the same training step (load batch → features → loss → backward → AdamW step) with
each data source, side by side in one run. Run from the repository root::

    .venv/bin/python benchmarks/feature_cache.py [--steps 12] [--routes 6] [--batch-size 4]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("WANDB_MODE", "disabled")

TARGET = 5.0


def build_dataset(root: Path, routes: int) -> None:
    from lad_drive.pipeline import _lad_data

    src, shards = root / "data" / "embedded" / "routes", root / "data" / "embedded" / "shards"
    _lad_data(["testgen", src, "--routes", routes, "--seed", 0, "--image-size", "200x150", "--lidar-points", 1500])
    _lad_data(["pack", src, shards, "--config", "embedded", "--workers", 1, "--no-progress"])
    _lad_data(["anchors", shards, "--out", root / "data" / "embedded" / "anchors", "--k", 8])


def time_steps(cfg, steps: int, warmup: int) -> list[float]:
    """Seconds per training step (data loading included) after ``warmup`` untimed steps."""
    import torch

    from lad_drive.data.datamodule import ClipDataModule
    from lad_drive.training.fit import build_system
    from lad_drive.training.optim import build_optimizer, parameter_groups

    torch.manual_seed(0)
    system = build_system(cfg)
    dm = ClipDataModule(cfg.data, system.tokenizer, seed=0)
    dm.setup("fit")
    optimizer = build_optimizer(parameter_groups(system.model, float(cfg.optim.weight_decay)), cfg.optim)
    system.train()
    times: list[float] = []
    while len(times) < steps:
        iterator = iter(dm.train_dataloader())
        while len(times) < steps:
            start = time.perf_counter()
            try:
                batch = next(iterator)
            except StopIteration:
                break
            with torch.autocast("cpu", dtype=torch.bfloat16):
                loss = system.model.training_loss(batch["features"], batch["targets"], lambda_action=1.0)["loss"]
            loss.backward()
            optimizer.step()
            optimizer.zero_grad(set_to_none=True)
            elapsed = time.perf_counter() - start
            if warmup > 0:
                warmup -= 1
            else:
                times.append(elapsed)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=12, help="timed steps per data source")
    parser.add_argument("--warmup", type=int, default=2, help="untimed steps first")
    parser.add_argument("--routes", type=int, default=6, help="generated routes")
    parser.add_argument("--batch-size", type=int, default=4)
    args = parser.parse_args()

    from omegaconf import open_dict
    from rich.console import Console
    from rich.table import Table

    with tempfile.TemporaryDirectory(prefix="lad-bench-cache-") as tmp:
        root = Path(tmp)
        os.environ.update({"LAD_ROOT": str(root), "LAD_DATA_DIR": str(root / "data"),
                           "LAD_OUTPUT_DIR": str(root / "outputs")})
        build_dataset(root, args.routes)

        from lad_drive.config import compose
        from lad_drive.models.vision import build_vision_encoder
        from lad_drive.training.feature_cache import build_feature_cache
        from lad_drive.training.pretrain_encoder import save_encoder

        cfg = compose(["experiment=tiny", f"data.batch_size={args.batch_size}", "data.num_workers=0"])
        encoder = save_encoder(build_vision_encoder(cfg.model.vision_encoder), root / "encoder.pt", {})
        with open_dict(cfg):
            cfg.model.vision_encoder.checkpoint = str(encoder)
        t0 = time.perf_counter()
        build_feature_cache(cfg, root / "features", progress=False)
        cache_s = time.perf_counter() - t0
        live = time_steps(cfg, args.steps, args.warmup)
        cached_cfg = cfg.copy()
        with open_dict(cached_cfg):
            cached_cfg.data.features_dir = str(root / "features")
        cached = time_steps(cached_cfg, args.steps, args.warmup)

    live_ms, cached_ms = 1000 * statistics.median(live), 1000 * statistics.median(cached)
    ratio = live_ms / cached_ms
    table = Table(title=f"finetune step, tiny config, batch {args.batch_size} (median of {args.steps} steps)")
    table.add_column("data source")
    table.add_column("step (ms)", justify="right")
    table.add_column("min (ms)", justify="right")
    table.add_row("live encoder (clip shards)", f"{live_ms:.1f}", f"{1000 * min(live):.1f}")
    table.add_row("feature shards (cached tokens)", f"{cached_ms:.1f}", f"{1000 * min(cached):.1f}")
    table.add_row("one-off cache build (s)", f"{cache_s:.1f}", "")
    Console().print(table)
    print(f"feature_cache: {ratio:.2f}x (target >= {TARGET:.0f}x)")


if __name__ == "__main__":
    main()
