"""The two-stage curriculum is a pure function of the epoch; the LR schedule is the paper's warmup + cosine;
weight decay skips biases and norms."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from lad_drive.errors import ConfigError
from lad_drive.training.curriculum import CurriculumCallback, parse_stages, stage_epochs, stage_for_epoch
from lad_drive.training.optim import parameter_groups, warmup_cosine_factor

PAPER_STAGES = [
    {"name": "spatial_grounding", "start_epoch": 0, "lambda_action": 0.0},
    {"name": "semantic_alignment", "start_epoch": 3, "lambda_action": 1.0},
]


def test_paper_curriculum_splits_six_epochs_equally():
    stages = parse_stages(PAPER_STAGES)
    lambdas = [stage_for_epoch(stages, e)[1].lambda_action for e in range(6)]
    assert lambdas == [0, 0, 0, 1, 1, 1]
    assert stage_epochs(PAPER_STAGES, 6) == [("spatial_grounding", 0, 3), ("semantic_alignment", 3, 6)]


class _Module:
    lambda_action = None
    curriculum_stage = None


def test_callback_sets_lambda_from_the_epoch_alone():
    """A callback created fresh (as after a resume) at epoch 4 lands in stage 2: no saved state is needed."""
    module = _Module()
    CurriculumCallback(PAPER_STAGES).apply(module, epoch=4)
    assert module.lambda_action == 1.0 and module.curriculum_stage == 1
    CurriculumCallback(PAPER_STAGES).apply(module, epoch=0)
    assert module.lambda_action == 0.0 and module.curriculum_stage == 0


@pytest.mark.parametrize(
    "stages, message",
    [
        ([], "is empty"),
        ([{"name": "a", "start_epoch": 1, "lambda_action": 0}], "first stage must start at epoch 0"),
        (PAPER_STAGES + [{"name": "c", "start_epoch": 3, "lambda_action": 1}], "increase strictly"),
    ],
)
def test_bad_curricula_are_config_errors(stages, message):
    with pytest.raises(ConfigError, match=message):
        parse_stages(stages)


def test_warmup_then_cosine_hits_the_paper_values():
    init, peak, low, warm, total = 5e-7, 2e-5, 1e-6, 100, 1100
    lr = [warmup_cosine_factor(s, warm, total, init, peak, low) * peak for s in range(total + 1)]
    assert lr[0] == pytest.approx(init)
    assert lr[warm // 2] == pytest.approx((init + peak) / 2)
    assert lr[warm] == pytest.approx(peak)
    assert lr[warm + (total - warm) // 2] == pytest.approx((peak + low) / 2)
    assert lr[total] == pytest.approx(low)
    after = lr[warm:]
    assert all(b <= a + 1e-15 for a, b in zip(after, after[1:])), "cosine decay is monotonic"
    assert math.isclose(max(lr), peak)


def test_weight_decay_only_on_matrices_and_only_trainable():
    model = nn.Sequential(nn.Linear(4, 8), nn.LayerNorm(8), nn.Linear(8, 2))
    model[2].weight.requires_grad_(False)
    groups = parameter_groups(model, weight_decay=0.1)
    decay = {id(p) for p in groups[0]["params"]}
    no_decay = {id(p) for p in groups[1]["params"]}
    assert groups[0]["weight_decay"] == 0.1 and groups[1]["weight_decay"] == 0.0
    assert decay == {id(model[0].weight)}
    assert no_decay == {id(model[0].bias), id(model[1].weight), id(model[1].bias), id(model[2].bias)}


def test_everything_frozen_is_a_config_error():
    model = nn.Linear(2, 2).requires_grad_(False)
    with pytest.raises(ConfigError, match="no trainable parameters"):
        parameter_groups(model, 0.1)


def test_scheduler_steps_per_optimizer_step():
    from omegaconf import OmegaConf

    from lad_drive.training.optim import build_optimizer, build_scheduler

    cfg = OmegaConf.create({"lr": 1e-3, "init_lr": 1e-5, "min_lr": 1e-4, "warmup_steps": 2, "betas": [0.9, 0.999]})
    param = nn.Parameter(torch.zeros(2, 2))
    opt = build_optimizer([{"params": [param], "weight_decay": 0.0}], cfg)
    sched = build_scheduler(opt, cfg, total_steps=4)
    seen = []
    for _ in range(5):
        seen.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    assert seen == pytest.approx([1e-5, (1e-5 + 1e-3) / 2, 1e-3, (1e-3 + 1e-4) / 2, 1e-4])


def test_optim_fused_picks_torchs_one_kernel_adamw_with_the_same_update():
    """``optim.fused`` is a speed knob: the same AdamW update in one kernel, equal up to float rounding."""
    from omegaconf import OmegaConf

    from lad_drive.training.optim import build_optimizer

    torch.manual_seed(0)
    start, grads = torch.randn(64, 32), [torch.randn(64, 32) for _ in range(5)]
    finals = {}
    for fused in (False, True):
        cfg = OmegaConf.create({"lr": 1e-3, "betas": [0.9, 0.999], "eps": 1e-8, "fused": fused})
        param = nn.Parameter(start.clone())
        opt = build_optimizer([{"params": [param], "weight_decay": 0.1}], cfg)
        assert bool(opt.defaults["fused"]) is fused
        for grad in grads:
            param.grad = grad.clone()
            opt.step()
        finals[fused] = param.detach()
    assert not torch.equal(finals[False], start)
    torch.testing.assert_close(finals[True], finals[False], rtol=0, atol=1e-6)
