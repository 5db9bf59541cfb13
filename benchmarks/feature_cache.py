"""Finetuning step time on feature shards (`lad-data cache-features`) vs the live frozen encoder, per encoder config.

Builds a small dataset in a temporary folder (data tools' route generator → pack → anchors), then, for each
encoder config, saves the encoder's (random) weights as its checkpoint, caches the encoder tokens, and times the
same training step (load batch → features → loss → backward → AdamW step) with each data source, alternating live
and cached steps so both see the same machine load. Two encoder configs:

* ``tiny``: the tiny experiment as it is (small CPU encoder, 25 × 64 tokens per frame);
* ``lmdrive``: the tiny experiment with the paper's LMDrive encoder (``model.vision_encoder`` of
  ``experiment=paper``: ResNet-50d cameras + PointPillars LiDAR + transformer, 106 × 256 tokens per frame) and
  the paper's camera input sizes (``data.features.image_sizes`` of ``experiment=paper``); Q-Former, Llama and
  decoder stay tiny. This is the case the cache exists for; the last line reports its ratio.

The encoder's share of the live step is measured with forward hooks on the model's vision encoder. Run from the
repository root::

    .venv/bin/python benchmarks/feature_cache.py [--encoders tiny lmdrive] [--steps N] [--batch-size B] ...

On a CPU shared with other jobs, two OpenMP threads per process slow both steps by several times and
unevenly (many small ops suffer most); ``--threads 1`` gives steadier figures there.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("WANDB_MODE", "disabled")

NAME = "feature_cache"
TARGET = 5.0
ENCODERS = ("tiny", "lmdrive")
TABLE_WIDTH = 190  # one line per config even when stdout is not a terminal


@dataclass(frozen=True)
class EncoderSetup:
    """Default sizes of one benchmarked config (command-line flags override them for every config)."""

    steps: int
    warmup: int
    batch_size: int
    max_frames: int | None  # None: the tiny experiment's data.max_frames
    shards_per_split: int | None  # None: every packed shard; a few keep the LMDrive cache build short


# The LMDrive encoder takes seconds per frame on 2 CPU cores: one clip of 4 frames per step, one shard per split.
SETUPS = {
    "tiny": EncoderSetup(steps=12, warmup=2, batch_size=4, max_frames=None, shards_per_split=None),
    "lmdrive": EncoderSetup(steps=3, warmup=1, batch_size=1, max_frames=4, shards_per_split=1),
}


@dataclass
class StepTimes:
    step: list[float] = field(default_factory=list)
    encoder: list[float] = field(default_factory=list)
    load: list[float] = field(default_factory=list)


@dataclass
class Row:
    name: str
    batch_size: int
    frames: int
    steps: int
    encoder_params_m: float
    cache_s: float
    live: StepTimes
    cached: StepTimes

    @property
    def live_ms(self) -> float:
        return 1000 * statistics.median(self.live.step)

    @property
    def cached_ms(self) -> float:
        return 1000 * statistics.median(self.cached.step)

    @property
    def ratio(self) -> float:
        return self.live_ms / self.cached_ms

    @property
    def encoder_share(self) -> float:
        return sum(self.live.encoder) / sum(self.live.step)

    @property
    def cached_load_share(self) -> float:
        return sum(self.cached.load) / sum(self.cached.step)


def build_dataset(root: Path, routes: int) -> None:
    """The pipeline's data stage on testgen routes (``root`` is the data dir the composed config points at)."""
    from lad_drive.config import compose
    from lad_drive.pipeline import STAGES, PipelineState

    cfg = compose(["experiment=tiny", "data.source=testgen", f"data.generate.num_routes={routes}",
                   "data.generate.seed=0", "data.generate.testgen_lidar_points=1500", "data.pack.seed=0",
                   "data.anchors.k=8", "data.anchors.seed=0", f"paths.data_dir={root / 'data'}"])
    STAGES["data"](cfg, PipelineState())


class EncoderTimer:
    """Wall time spent inside a module's forward calls (pre/post forward hooks), summed until ``pop``."""

    def __init__(self, module):
        self._start = 0.0
        self._total = 0.0
        module.register_forward_pre_hook(self._begin)
        module.register_forward_hook(self._end)

    def _begin(self, module, inputs) -> None:
        self._start = time.perf_counter()

    def _end(self, module, inputs, output) -> None:
        self._total += time.perf_counter() - self._start

    def pop(self) -> float:
        total, self._total = self._total, 0.0
        return total


class StepRunner:
    """One training setup (system, data module, AdamW) that runs and times single finetune steps."""

    def __init__(self, cfg):
        import torch

        from lad_drive.data.datamodule import ClipDataModule
        from lad_drive.training.fit import build_system, check_feature_cache
        from lad_drive.training.optim import build_optimizer, parameter_groups

        torch.manual_seed(0)
        self.system = build_system(cfg)
        check_feature_cache(cfg, self.system.model.vision_encoder)  # cached tokens are this encoder's (sha256)
        self.datamodule = ClipDataModule(cfg.data, self.system.tokenizer, seed=0)
        self.datamodule.setup("fit")
        self.optimizer = build_optimizer(parameter_groups(self.system.model, float(cfg.optim.weight_decay)), cfg.optim)
        self.system.train()
        self.timer = EncoderTimer(self.system.model.vision_encoder)
        self._batches = iter(())

    def _next_batch(self) -> tuple[dict, float]:
        """The next training batch and the seconds its fetch took; a new epoch's loader (untimed) when the
        current one is exhausted."""
        fresh = False
        while True:
            start = time.perf_counter()
            try:
                return next(self._batches), time.perf_counter() - start
            except StopIteration:
                if fresh:
                    raise SystemExit("the training loader yields no batch: generate more routes (--routes)") from None
                self._batches, fresh = iter(self.datamodule.train_dataloader()), True

    def step(self, times: StepTimes | None) -> None:
        """One step (data loading included); appended to ``times`` unless it is a warm-up step (None)."""
        import torch

        batch, load_s = self._next_batch()
        start = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16):
            loss = self.system.model.training_loss(batch["features"], batch["targets"], lambda_action=1.0)["loss"]
        loss.backward()
        self.optimizer.step()
        self.optimizer.zero_grad(set_to_none=True)
        compute_s, in_encoder = time.perf_counter() - start, self.timer.pop()
        if times is not None:
            times.step.append(load_s + compute_s)
            times.encoder.append(in_encoder)
            times.load.append(load_s)


def time_side_by_side(live_cfg, cached_cfg, steps: int, warmup: int) -> tuple[StepTimes, StepTimes]:
    """Alternate live and cached steps, so both see the same machine load (the CPU may be shared)."""
    runners = StepRunner(live_cfg), StepRunner(cached_cfg)
    live, cached = StepTimes(), StepTimes()
    for i in range(warmup + steps):
        for runner, times in zip(runners, (live, cached), strict=True):
            runner.step(times if i >= warmup else None)
    return live, cached


def encoder_config(name: str, setup: EncoderSetup, batch_size: int, max_frames: int | None):
    """The tiny experiment, with the paper's LMDrive encoder and camera sizes swapped in for ``lmdrive``."""
    from omegaconf import open_dict

    from lad_drive.config import compose
    from lad_drive.data.datamodule import expand_shards

    cfg = compose(["experiment=tiny", f"data.batch_size={batch_size}", "data.num_workers=0"])
    with open_dict(cfg):
        if name == "lmdrive":
            paper = compose(["experiment=paper"])
            cfg.model.vision_encoder = paper.model.vision_encoder.copy()
            cfg.data.features.image_sizes = paper.data.features.image_sizes.copy()
        if max_frames is not None:
            cfg.data.max_frames = max_frames
        if setup.shards_per_split is not None:
            for split in ("train", "val"):
                key = f"{split}_urls"
                cfg.data[key] = expand_shards(cfg.data[key], f"data.{key}")[: setup.shards_per_split]
    return cfg


def run_encoder(name: str, args: argparse.Namespace, root: Path) -> Row:
    import torch
    from omegaconf import open_dict

    from lad_drive.models.vision import build_vision_encoder
    from lad_drive.training.feature_cache import build_feature_cache
    from lad_drive.training.pretrain_encoder import save_encoder

    setup = SETUPS[name]
    steps = args.steps or setup.steps
    warmup = setup.warmup if args.warmup is None else args.warmup
    batch_size = args.batch_size or setup.batch_size
    cfg = encoder_config(name, setup, batch_size, args.max_frames or setup.max_frames)
    torch.manual_seed(0)
    encoder = build_vision_encoder(cfg.model.vision_encoder)
    params_m = sum(p.numel() for p in encoder.parameters()) / 1e6
    checkpoint = save_encoder(encoder, root / f"encoder-{name}.pt", {"benchmark": NAME, "weights": "random"})
    del encoder
    with open_dict(cfg):
        cfg.model.vision_encoder.checkpoint = str(checkpoint)
    features_dir = root / f"features-{name}"
    t0 = time.perf_counter()
    build_feature_cache(cfg, features_dir, progress=not args.no_progress)
    cache_s = time.perf_counter() - t0
    cached_cfg = cfg.copy()
    with open_dict(cached_cfg):
        cached_cfg.data.features_dir = str(features_dir)
    live, cached = time_side_by_side(cfg, cached_cfg, steps, warmup)
    return Row(name, batch_size, int(cfg.data.max_frames), steps, params_m, cache_s, live, cached)


def print_table(rows: list[Row], threads: int) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title="finetune step: live frozen encoder (clip shards) vs cached tokens (feature shards), "
                        f"median over timed steps, {threads} torch thread(s)")
    for column, justify in [("encoder config", "left"), ("enc. params (M)", "right"), ("batch x frames", "right"),
                            ("steps", "right"), ("live (ms)", "right"), ("live min (ms)", "right"),
                            ("cached (ms)", "right"), ("cached min (ms)", "right"), ("ratio", "right"),
                            ("cache build (s)", "right"), ("encoder share of live", "right"),
                            ("data share of cached", "right")]:
        table.add_column(column, justify=justify)
    for r in rows:
        table.add_row(r.name, f"{r.encoder_params_m:.1f}", f"{r.batch_size} x {r.frames}", str(r.steps),
                      f"{r.live_ms:.1f}", f"{1000 * min(r.live.step):.1f}", f"{r.cached_ms:.1f}",
                      f"{1000 * min(r.cached.step):.1f}", f"{r.ratio:.2f}x", f"{r.cache_s:.1f}",
                      f"{100 * r.encoder_share:.0f}%", f"{100 * r.cached_load_share:.0f}%")
    Console(width=TABLE_WIDTH).print(table)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--encoders", nargs="+", choices=ENCODERS, default=list(ENCODERS),
                        help="encoder configs to compare (the last line reports lmdrive when it runs)")
    parser.add_argument("--steps", type=int, default=None, help="timed steps per data source (default per config)")
    parser.add_argument("--warmup", type=int, default=None, help="untimed steps first (default per config)")
    parser.add_argument("--batch-size", type=int, default=None, help="clips per batch (default per config)")
    parser.add_argument("--max-frames", type=int, default=None, help="data.max_frames (default per config)")
    parser.add_argument("--routes", type=int, default=6, help="generated routes")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch intra-op threads (default: torch's choice); 1 avoids OpenMP oversubscription "
                             "when other jobs share the cores")
    parser.add_argument("--no-progress", action="store_true", help="no cache-build progress bars")
    args = parser.parse_args()

    import torch

    if args.threads is not None:
        torch.set_num_threads(args.threads)

    rows: list[Row] = []
    with tempfile.TemporaryDirectory(prefix="lad-bench-cache-") as tmp:
        root = Path(tmp)
        os.environ.update({"LAD_ROOT": str(root), "LAD_DATA_DIR": str(root / "data"),
                           "LAD_OUTPUT_DIR": str(root / "outputs")})
        build_dataset(root, args.routes)
        for name in args.encoders:
            rows.append(run_encoder(name, args, root))

    print_table(rows, torch.get_num_threads())
    headline = next((r for r in rows if r.name == "lmdrive"), rows[-1])
    label = "" if headline.name == "lmdrive" else f" [{headline.name} encoder]"
    print(f"{NAME}: {headline.ratio:.1f}x (target >= {TARGET:.0f}x){label}")


if __name__ == "__main__":
    main()
