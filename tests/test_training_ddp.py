"""DDP with 2 CPU processes (gloo) on the tiny config: ranks train on disjoint shards, uneven shard counts do not
hang (train: fixed-length resampled epochs; validation: 2 vs 1 shards), and the cross-rank validation metrics
equal a single-process evaluation of the same weights."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch
from lightning.pytorch.strategies import DDPStrategy
from omegaconf import open_dict
from test_training_datamodule import write_split
from test_training_system import micro_config, write_anchors


class KeyRecorder(pl.Callback):
    """Writes the clip keys every rank saw (train and validation) to ``<folder>/keys_rank<r>.json``."""

    def __init__(self, folder: str):
        self.folder = folder
        self.seen = {"train": [], "val": []}

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        self.seen["train"] += batch["keys"]

    def on_validation_batch_start(self, trainer, pl_module, batch, batch_idx, dataloader_idx=0):
        self.seen["val"] += batch["keys"]

    def on_fit_end(self, trainer, pl_module):
        digest = sum(float(p.double().sum()) for p in pl_module.parameters())
        out = {**self.seen, "param_sum": digest, "metrics": pl_module.last_val_metrics}
        Path(self.folder, f"keys_rank{trainer.global_rank}.json").write_text(json.dumps(out))


@pytest.mark.slow
def test_ddp_two_gloo_processes(tmp_path, monkeypatch, lad_roots):
    lad_roots(tmp_path, tmp_path / "outputs")
    shards = tmp_path / "data" / "embedded" / "shards"
    write_split(shards, "train", 5, 2)  # uneven: rank 0 gets 3 shards, rank 1 gets 2
    write_split(shards, "val", 3, 1)    # uneven: 2 validation clips on rank 0, 1 on rank 1
    write_anchors(tmp_path / "data" / "embedded" / "anchors")
    cfg = micro_config(tmp_path, [f"data.train_urls='{shards}/train-{{000000..000004}}.tar'",
                                  f"data.val_urls='{shards}/val-{{000000..000002}}.tar'",
                                  "data.batch_size=1", "model.diffusion.deterministic=true"])
    from lad_drive.training import fit as fit_module

    real_build_trainer = fit_module.build_trainer

    def ddp_trainer(cfg, **overrides):
        strategy = DDPStrategy(process_group_backend="gloo", start_method="spawn", find_unused_parameters=True,
                               broadcast_buffers=False)
        trainer, loggers = real_build_trainer(cfg, **overrides, devices=2, strategy=strategy)
        trainer.callbacks.append(KeyRecorder(str(tmp_path)))
        return trainer, loggers

    monkeypatch.setattr(fit_module, "build_trainer", ddp_trainer)
    with socket.socket() as sock:  # a free port for the gloo rendezvous
        sock.bind(("127.0.0.1", 0))
        monkeypatch.setenv("MASTER_PORT", str(sock.getsockname()[1]))
    result = fit_module.fit(cfg, max_epochs=1)
    ranks = [json.loads((tmp_path / f"keys_rank{r}.json").read_text()) for r in range(2)]
    shard_of = lambda key: int(key.split("_s")[1].split("_")[0])  # noqa: E731
    train_shards = [{shard_of(k) for k in r["train"]} for r in ranks]
    assert train_shards[0] <= {0, 2, 4} and train_shards[1] <= {1, 3}, train_shards
    assert len(ranks[0]["train"]) == len(ranks[1]["train"]) == 2  # same step count on both ranks
    assert sorted(ranks[0]["val"]) == ["val_s0_c0", "val_s2_c0"] and ranks[1]["val"] == ["val_s1_c0"]
    assert ranks[0]["param_sum"] == pytest.approx(ranks[1]["param_sum"], rel=1e-6), "DDP keeps replicas in sync"

    # Single process, same weights, all validation clips: the cross-rank sums give the same metrics.
    from lad_drive.data.datamodule import ClipDataModule
    from lad_drive.eval.metrics import OpenLoopMetrics
    from lad_drive.training.checkpoint import load_system

    system = load_system(result["last_ckpt"])
    with open_dict(cfg):
        cfg.data.batch_size = 3
    dm = ClipDataModule(cfg.data, system.tokenizer)
    dm.setup("validate")
    acc = OpenLoopMetrics()
    for batch in dm.val_dataloader():
        acc.update(system.model.predict(batch["features"]), batch["targets"], batch["features"]["frame_mask"])
    single = acc.compute()
    ddp = ranks[0]["metrics"]
    assert ddp["num_frames"] == single["num_frames"]
    for key in ("ade", "fde", "min_ade", "action_accuracy"):
        assert ddp[key] == pytest.approx(single[key], abs=1e-4), key
    assert torch.isfinite(torch.tensor(result["metrics"]["val/loss"]))
