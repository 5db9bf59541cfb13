"""Every experiment in conf/experiment/ composes, instantiates its data/model pieces and trains one step at
tiny size (paper scale swaps in the tiny model and embedded data, since LLaVA weights are not available here)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from test_model_support import smol_data_dirs
from test_training_features import make_clip

from data_tools.smol_llm import REQUIRED_FILES
from lad_drive.config import compose, experiment_names
from lad_drive.data.collate import collate_clips
from lad_drive.data.features import ClipFeatureBuilder
from lad_drive.training.optim import build_optimizer, parameter_groups

EXPERIMENTS = experiment_names()
TABLE_ROWS = {"table3_baseline", "table3_baseline_ft", "table3_diffusion", "table3_lat", "table3_ego", "table3_lat_ego",
              "table3_lat_long_ego", "table4_d128", "table4_d256", "table4_d512", "table4_d1024", "table4_d4096_bypass"}
TINY_SCALE = ["model=tiny", "data=embedded", "trainer=cpu"]


def test_every_paper_row_has_an_experiment():
    assert {"tiny", "paper", "pretrain_encoder"} | TABLE_ROWS <= set(EXPERIMENTS)


def _converted_smol_llm() -> Path | None:
    """The real SmolLM2 folder `make smol-llm` converted, with every file the loader needs (lad_env moves the data
    root to a temporary folder, so the `smol` experiment must be told where the weights are, or skip without them)."""
    for root in smol_data_dirs():
        folder = root / "SmolLM2-135M-Instruct"
        if all((folder / name).is_file() for name in REQUIRED_FILES):
            return folder
    return None


def _anchors():
    t = np.arange(1, 6) * 0.5
    return np.stack([np.stack([v * t, c * t], -1) for v in (1, 3) for c in (-0.5, 0, 0.5)]).astype(np.float32)


# One representative per model family runs in the fast suite; the sweep over every experiment is slow-marked.
FAST = {"tiny", "paper", "table3_baseline", "table4_d4096_bypass"}


@pytest.mark.parametrize(
    "experiment", [e if e in FAST else pytest.param(e, marks=pytest.mark.slow) for e in EXPERIMENTS]
)
def test_experiment_trains_one_step_at_tiny_size(experiment, lad_env):
    from lad_drive.training.system import LADDriveSystem

    overrides = [f"experiment={experiment}"] + (TINY_SCALE if experiment == "paper" else [])
    if experiment == "smol":
        folder = _converted_smol_llm()
        if folder is None:
            pytest.skip("no converted SmolLM2 in data/smol/ (run `make smol-llm` once)")
        overrides.append(f"model.llm.path={folder}")
    cfg = compose(overrides)
    assert cfg.experiment_name == experiment
    stats = {"normalisation": {"low": [-2.0, -4.0], "high": [10.0, 4.0]}}
    torch.manual_seed(0)
    system = LADDriveSystem(OmegaConf.to_container(cfg.model, resolve=True),
                            OmegaConf.to_container(cfg.optim, resolve=True),
                            OmegaConf.to_container(cfg.training, resolve=True), _anchors().tolist(), stats)
    features_cfg = OmegaConf.to_container(cfg.data.features, resolve=True) | {"lidar_max_points": 128}
    builder = ClipFeatureBuilder(features_cfg, system.tokenizer, train=True)
    batch = collate_clips([builder.sample(make_clip(3, key="a")), builder.sample(make_clip(2, key="b", seed=1))],
                          builder.pad_token_id)
    opt = build_optimizer(parameter_groups(system.model, float(cfg.optim.weight_decay)), cfg.optim)
    system.train()
    losses = system.model.training_loss(batch["features"], batch["targets"], lambda_action=1.0)
    assert torch.isfinite(losses["loss"]) and losses["loss"] > 0
    losses["loss"].backward()
    trained = [p for p in system.model.parameters() if p.requires_grad]
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in trained)
    opt.step()
    system.eval()
    out = system.model.predict(batch["features"], generator=torch.Generator().manual_seed(0))
    assert out["trajectory"].shape == (2, 3, 5, 2) and out["action_probs"].shape == (2, 3, 6)
    expected_modes = 1 if cfg.model.kind == "regression" else len(_anchors())
    assert out["modes"].shape[2] == expected_modes


def test_table_rows_differ_only_in_their_documented_keys(lad_env):
    base = compose(["experiment=tiny"])
    rows = {
        "table3_baseline": ("model.kind", "regression"),
        "table3_diffusion": ("model.diffusion.state_intent.use_lateral", False),
        "table3_lat": ("model.diffusion.state_intent.use_ego", False),
        "table3_ego": ("model.diffusion.state_intent.use_lateral", False),
        "table3_lat_long_ego": ("model.diffusion.state_intent.use_longitudinal", True),
        "table4_d256": ("model.diffusion.d_model", 256),
        "table4_d4096_bypass": ("model.diffusion.bottleneck", "bypass"),
    }
    for name, (key, value) in rows.items():
        cfg = compose([f"experiment={name}"])
        assert OmegaConf.select(cfg, key) == value, name
        assert cfg.data == base.data and cfg.trainer.max_epochs == base.trainer.max_epochs, f"{name} keeps tiny scale"
