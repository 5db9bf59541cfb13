"""Paraphrase augmentation (``data.features.augment.paraphrase_probability``): a training window's instruction is
re-drawn from its id's paraphrases with the same arguments; validation and the agent keep the text, and 0 draws
nothing (so a recipe without it trains bit for bit as before)."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

from lad_drive.data.features import ClipFeatureBuilder
from lad_drive.data.instructions import InstructionTable
from lad_drive.data.paraphrase import Paraphraser
from lad_drive.errors import ConfigError

TABLE = InstructionTable.load()


def _id_of(rule: str) -> int:
    return next(i for i, e in TABLE.entries.items() if e.rule == rule)


def test_every_rendered_paraphrase_is_read_back_and_redrawn_with_its_arguments():
    paraphraser, rng, gen = Paraphraser(TABLE), np.random.default_rng(0), torch.Generator().manual_seed(0)
    for instruction_id, entry in TABLE.entries.items():
        for args in ([], [23], [23, 4]):
            try:
                text = TABLE.render(instruction_id, args, rng)
            except ValueError:  # the id needs more arguments
                continue
            assert paraphraser.fills(instruction_id, text) is not None, text
            drawn = {paraphraser.paraphrase(instruction_id, text, gen) for _ in range(60)}
            assert drawn <= {TABLE.render(instruction_id, args, np.random.default_rng(s)) for s in range(200)}
            assert len(drawn) > 1 or len(entry.paraphrases) == 1, (text, drawn)
            numbers = set(re.findall(r"\d+", text))
            assert all(set(re.findall(r"\d+", d)) == numbers for d in drawn)


def test_the_t_junction_right_turn_reaches_every_wording():
    text = "Turn right at the next T-junction."
    gen = torch.Generator().manual_seed(1)
    drawn = {Paraphraser(TABLE).paraphrase(_id_of("Turn-04-R"), text, gen) for _ in range(60)}
    assert "At the next T-junction, go right." in drawn and len(drawn) == 4


def test_a_text_from_another_table_is_kept():
    gen = torch.Generator().manual_seed(0)
    assert Paraphraser(TABLE).paraphrase(_id_of("Turn-04-R"), "Hang a right at the tee.", gen) == \
        "Hang a right at the tee."


def features_cfg(p: float) -> dict:
    return {"cameras": ["front"], "max_frames": 4, "augment": {"enabled": False, "paraphrase_probability": p}}


def test_only_training_paraphrases_and_off_draws_nothing():
    clip = {"instruction": "Turn right at the next T-junction.", "instruction_id": _id_of("Turn-04-R")}
    gen = torch.Generator().manual_seed(0)
    assert ClipFeatureBuilder(features_cfg(1.0), train=False).maybe_paraphrase(clip, gen) is clip
    before = gen.get_state().clone()
    assert ClipFeatureBuilder(features_cfg(0.0), train=True).maybe_paraphrase(clip, gen) is clip
    assert torch.equal(gen.get_state(), before)
    always = ClipFeatureBuilder(features_cfg(1.0), train=True)
    texts = {always.maybe_paraphrase(clip, gen)["instruction"] for _ in range(60)}
    assert len(texts) == 4 and all("right" in t for t in texts)
    assert always.maybe_paraphrase({**clip, "instruction_id": -1}, gen)["instruction"] == clip["instruction"]
    with pytest.raises(ConfigError, match="paraphrase_probability"):
        ClipFeatureBuilder(features_cfg(1.5), train=True)
