"""Every start of a run continues its history, and a damaged shard stops training or evaluation with one line.

* ``metrics.csv`` is append-only: resuming (stage 2 after stage 1, ``ckpt_path=``, a requeued job) keeps the rows
  of the earlier starts — Lightning's CSVLogger deleted them whenever the fixed log folder had content.
* wandb gets the run folder's id on every start (``resume: allow``), so an offline resume continues the same run.
* A truncated shard or a missing member raises a one-line DamagedShardError naming the shard and
  `lad-data verify` (in the main process and in DataLoader workers), not a reader traceback mid-epoch.
"""

from __future__ import annotations

import csv
import io
import os
import re
import shutil
import tarfile
from pathlib import Path

import pytest
from lightning.pytorch.loggers import WandbLogger
from omegaconf import OmegaConf, open_dict
from test_training_system import micro_config

from lad_drive.cli.evaluate import main as lad_eval
from lad_drive.config import CONF_DIR, compose
from lad_drive.errors import DamagedShardError


def _fit(cfg, **kw):
    from lad_drive.training.fit import fit

    return fit(cfg, **kw)


def _shards(root: Path) -> Path:
    return root / "data" / "embedded" / "shards"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One 1-epoch micro run on intact data (its data and checkpoint are reused, never modified)."""
    root = tmp_path_factory.mktemp("reliability")
    env = {"LAD_ROOT": str(root), "LAD_DATA_DIR": str(root / "data"), "LAD_OUTPUT_DIR": str(root / "outputs")}
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        cfg = micro_config(root)
        result = _fit(cfg, max_epochs=1)
    finally:
        for k, v in old.items():
            os.environ.pop(k) if v is None else os.environ.__setitem__(k, v)
    return root, cfg, result


def _metrics(cfg) -> list[dict]:
    with open(Path(cfg.paths.run_dir) / "csv" / "metrics.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _with_wandb(cfg):
    """``cfg`` with the wandb logger of conf/logger/wandb.yaml next to its CSV logger (offline in the tests)."""
    cfg = cfg.copy()
    with open_dict(cfg):
        cfg.logger = OmegaConf.merge(cfg.logger, OmegaConf.load(CONF_DIR / "logger" / "wandb.yaml"))
    return cfg


def test_resume_appends_to_metrics_csv_and_continues_the_wandb_run(run, tmp_path, lad_roots, capfd):
    """Stage 1 then a resumed stage 2 (`make train`): the CSV holds both epochs, wandb one run id throughout, and
    wandb prints no warning about the deprecated ``anonymous`` setting (Lightning passes it; we drop it)."""
    import wandb

    root, _, _ = run
    lad_roots(root, tmp_path / "outputs")
    cfg = _with_wandb(micro_config(root))
    first = _fit(cfg, max_epochs=1)
    wandb.finish()  # as when the process ends: the resume below starts wandb afresh
    before = _metrics(cfg)
    assert before and {r["epoch"] for r in before if r.get("train/loss_epoch")} == {"0"}
    _fit(cfg, max_epochs=2, ckpt_path=first["last_ckpt"])
    wandb.finish()
    after = _metrics(cfg)
    assert len(after) > len(before)
    assert [{k: r[k] for k in before[0]} for r in after[: len(before)]] == before, "earlier rows were rewritten"
    assert {r["epoch"] for r in after if r.get("train/loss_epoch")} == {"0", "1"}
    wandb_dir = Path(cfg.paths.run_dir) / "wandb"
    run_id = (wandb_dir / "lad_run_id").read_text().strip()
    offline_runs = sorted(p.name for p in wandb_dir.glob("offline-run-*"))
    # wandb appends "-1" to the folder of a resume that starts within the same second as the run before it
    same_run = re.compile(rf"offline-run-\d{{8}}_\d{{6}}-{re.escape(run_id)}(-\d+)?")
    assert offline_runs and all(same_run.fullmatch(name) for name in offline_runs), offline_runs
    assert "anonymous" not in capfd.readouterr().err


def test_wandb_run_id_belongs_to_the_run_folder(lad_env, monkeypatch):
    from lad_drive.training.tracking import build_loggers

    def wandb_id(run_name: str) -> str | None:
        monkeypatch.setenv("LAD_RUN_NAME", run_name)
        cfg = compose(["experiment=tiny", "logger=default"])
        (logger,) = [lg for lg in build_loggers(cfg) if isinstance(lg, WandbLogger)]
        assert logger._wandb_init.get("resume") == "allow"
        assert "anonymous" not in logger._wandb_init  # wandb warns whenever the key is passed, even as None
        return logger.version

    first = wandb_id("run-a")
    assert first and wandb_id("run-a") == first  # a later start of the same run folder
    assert wandb_id("run-b") not in (None, first)  # another run folder, another run


def _truncate(shard: Path) -> None:
    """Cut the shard mid-member (an odd length never ends on a 512-byte tar block)."""
    data = shard.read_bytes()
    shard.write_bytes(data[: len(data) // 2 | 1])


def _drop_member(shard: Path, suffix: str = ".waypoints.npy") -> None:
    with tarfile.open(shard) as tar:
        kept = [(m, tar.extractfile(m).read()) for m in tar if m.isfile() and not m.name.endswith(suffix)]
    with tarfile.open(shard, "w") as tar:
        for member, data in kept:
            member.size = len(data)
            tar.addfile(member, io.BytesIO(data))


DAMAGE = {"truncated": _truncate, "missing member": _drop_member}


def _damaged_copy(run_root: Path, root: Path, pattern: str, damage) -> Path:
    """A copy of the run's data under ``root`` with every shard matching ``pattern`` damaged."""
    shutil.copytree(run_root / "data", root / "data")
    shards = _shards(root)
    for shard in shards.glob(pattern):
        damage(shard)
    return shards


def _assert_one_line_about(message: str, shards: Path, split: str) -> None:
    assert "\n" not in message, message
    assert re.search(rf"{re.escape(str(shards))}/{split}-\d{{6}}\.tar: damaged clip shard", message), message
    assert f"lad-data verify {shards}" in message, message


@pytest.mark.parametrize("damage, workers", [("truncated", 0), ("truncated", 1), ("missing member", 0),
                                             ("missing member", 1)])
def test_damaged_train_shard_stops_training_with_one_line(run, tmp_path, lad_roots, damage, workers):
    shards = _damaged_copy(run[0], tmp_path, "train-*.tar", DAMAGE[damage])
    lad_roots(tmp_path, tmp_path / "outputs")
    cfg = micro_config(tmp_path, [f"data.num_workers={workers}"])
    with pytest.raises(DamagedShardError) as info:
        _fit(cfg, max_epochs=1)
    _assert_one_line_about(str(info.value), shards, "train")


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_openloop_on_a_damaged_shard_is_one_line(run, tmp_path, capsys, damage):
    _, _, result = run
    shards = _damaged_copy(run[0], tmp_path, "val-000001.tar", DAMAGE[damage])
    code = lad_eval(["openloop", "--ckpt", result["last_ckpt"], "--shards", str(shards / "val-{000000..000001}.tar"),
                     "--out", str(tmp_path / "eval"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("lad-eval openloop: error: ") and "Traceback" not in err
    _assert_one_line_about(err.strip(), shards, "val")
    assert "val-000001.tar" in err


def test_lightning_console_noise_is_dropped_and_its_other_lines_kept():
    """Every stage builds a Trainer, and Lightning greets each with a hardware census and an advertisement:
    ``quiet_lightning`` (called by every trainer the pipeline builds) drops those lines, never the ones that say
    what happened (a fit that stopped, a checkpoint restored)."""
    import logging

    from lightning.pytorch.utilities.rank_zero import rank_zero_info

    from lad_drive.training.fit import quiet_lightning

    quiet_lightning()
    quiet_lightning()  # idempotent: one filter however many trainers
    log = logging.getLogger("lightning.pytorch.utilities.rank_zero")
    seen: list[str] = []
    handler = logging.Handler(logging.INFO)
    handler.emit = lambda record: seen.append(record.getMessage())
    log.addHandler(handler)
    try:
        for line in ("GPU available: False, used: False", "TPU available: False, using: 0 TPU cores",
                     "💡 Tip: For seamless cloud logging and experiment tracking, try installing [litlogger]",
                     "Loading `train_dataloader` to estimate number of stepping batches.",
                     "`Trainer.fit` stopped: `max_epochs=2` reached."):
            rank_zero_info(line)
    finally:
        log.removeHandler(handler)
    assert seen == ["`Trainer.fit` stopped: `max_epochs=2` reached."]
    assert sum(type(f).__name__ == "_LightningNoiseFilter" for f in log.filters) == 1
