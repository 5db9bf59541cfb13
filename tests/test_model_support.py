"""Shared builders for the model tests (no tests here): a tiny model (contract C3) and a random C2 batch."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

from lad_drive.config import compose
from lad_drive.constants import CAMERA_VIEWS, ROAD_BEV_CELLS
from lad_drive.models import WordTokenizer, build_model

TEXTS = ["Turn left at the next intersection.", "Follow the lane.", "Go straight.", "Change lanes to the right."]


def tiny_cfg(overrides: list[str] | None = None):
    return compose(["model=tiny", *(overrides or [])]).model


def tiny_model(overrides: list[str] | None = None, seed: int = 0, anchors=None, anchor_stats=None):
    torch.manual_seed(seed)
    tokenizer = WordTokenizer.from_texts(TEXTS, max_length=16)
    return build_model(tiny_cfg(overrides), anchors=anchors, anchor_stats=anchor_stats, tokenizer=tokenizer)


def random_batch(model, batch: int = 2, frames: int = 5, points: int = 256, image: int = 32, seed: int = 0):
    """Features and targets with the C2 keys; clip 1 has its last two frames padded."""
    g = torch.Generator().manual_seed(seed)
    ids, mask = model.tokenizer.encode_batch([TEXTS[i % len(TEXTS)] for i in range(batch)])
    features = {f"rgb_{v}": torch.randn(batch, frames, 3, image, image, generator=g) for v in CAMERA_VIEWS}
    features.update(
        lidar=torch.randn(batch, frames, points, 4, generator=g) * 10,
        lidar_num_points=torch.full((batch, frames), points),
        ego_status=torch.randn(batch, frames, 3, generator=g),
        target_point=torch.randn(batch, frames, 2, generator=g),
        frame_mask=torch.ones(batch, frames, dtype=torch.bool),
        instruction_ids=ids,
        instruction_mask=mask,
    )
    if batch > 1:
        features["frame_mask"][1, frames - 2 :] = False
    targets = dict(
        waypoints=torch.cumsum(torch.rand(batch, frames, 5, 2, generator=g), dim=2),
        waypoint_mask=torch.ones(batch, frames, 5, dtype=torch.bool),
        lateral_action=torch.randint(0, 6, (batch, frames), generator=g),
        longitudinal_action=torch.randint(0, 4, (batch, frames), generator=g),
        end_flag=torch.zeros(batch, frames, dtype=torch.long),
        heading_offset=torch.zeros(batch, frames),  # the yaw augmentation's angle (rad): 0 = an unrotated clip
        road_bev=torch.full((batch, frames, ROAD_BEV_CELLS, ROAD_BEV_CELLS), float("nan")),  # drivable area: unknown
    )
    return features, targets


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """The model tests use tiny tensors: one intra-op thread avoids thread hand-off costs on a shared 2-core box."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def smol_data_dirs() -> list[Path]:
    """Where `make smol-llm` leaves the real SmolLM2 wheel and weights: ``$LAD_DATA_DIR/smol`` when set, then the
    checkout's ``data/smol`` (tests under ``lad_env`` point LAD_DATA_DIR at a temporary folder, so the checkout's
    copy is what they find)."""
    roots = [Path(os.environ["LAD_DATA_DIR"])] if os.environ.get("LAD_DATA_DIR") else []
    roots.append(Path(__file__).resolve().parents[1] / "data")
    return [root / "smol" for root in roots]
