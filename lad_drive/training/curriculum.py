"""The paper's two-stage curriculum as a Lightning Callback.

Stage 1 "spatial grounding" trains the trajectory decoder with λ_action = 0; stage 2 "semantic alignment" adds
the action cross-entropy (λ_action = 1). The stage is a *pure function of the epoch*, applied at every epoch
start, so a run resumed from ``last.ckpt`` lands in the right stage without any saved callback state.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import lightning.pytorch as pl

from lad_drive.errors import ConfigError


@dataclass(frozen=True)
class CurriculumStage:
    name: str
    start_epoch: int
    lambda_action: float


def parse_stages(stages: Sequence[Mapping[str, Any]]) -> tuple[CurriculumStage, ...]:
    """Validate ``training.curriculum.stages``: non-empty, first starts at epoch 0, strictly increasing starts."""
    parsed = tuple(
        CurriculumStage(str(s["name"]), int(s["start_epoch"]), float(s["lambda_action"])) for s in stages
    )
    if not parsed:
        raise ConfigError("training.curriculum.stages is empty")
    if parsed[0].start_epoch != 0:
        raise ConfigError("training.curriculum.stages: the first stage must start at epoch 0")
    starts = [s.start_epoch for s in parsed]
    if any(b <= a for a, b in zip(starts, starts[1:])):
        raise ConfigError(f"training.curriculum.stages: start epochs must increase strictly, got {starts}")
    return parsed


def stage_for_epoch(stages: Sequence[CurriculumStage], epoch: int) -> tuple[int, CurriculumStage]:
    """(index, stage) active at ``epoch``: the last stage whose start is <= epoch."""
    index = 0
    for i, stage in enumerate(stages):
        if stage.start_epoch <= epoch:
            index = i
    return index, stages[index]


class CurriculumCallback(pl.Callback):
    """Sets ``pl_module.lambda_action`` from the epoch and logs ``curriculum/stage`` and ``curriculum/lambda_action``."""

    def __init__(self, stages: Sequence[Mapping[str, Any]]):
        self.stages = parse_stages(stages)

    def apply(self, pl_module: pl.LightningModule, epoch: int) -> CurriculumStage:
        index, stage = stage_for_epoch(self.stages, epoch)
        pl_module.lambda_action = stage.lambda_action
        pl_module.curriculum_stage = index
        return stage

    def on_train_epoch_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self.apply(pl_module, trainer.current_epoch)

    def on_validation_epoch_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        # Validation (also a sanity check before the first epoch) uses the loss weights of the current epoch.
        self.apply(pl_module, trainer.current_epoch)

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if batch_idx == 0:
            pl_module.log("curriculum/stage", float(pl_module.curriculum_stage), on_step=True, on_epoch=False)
            pl_module.log("curriculum/lambda_action", float(pl_module.lambda_action), on_step=True, on_epoch=False)


def stage_epochs(stages: Sequence[Mapping[str, Any]], max_epochs: int) -> list[tuple[str, int, int]]:
    """``[(name, first_epoch, end_epoch_exclusive), ...]`` of a run of ``max_epochs`` (for the pipeline's stages)."""
    parsed = parse_stages(stages)
    bounds = [s.start_epoch for s in parsed] + [max_epochs]
    return [(s.name, min(bounds[i], max_epochs), min(bounds[i + 1], max_epochs)) for i, s in enumerate(parsed)]
