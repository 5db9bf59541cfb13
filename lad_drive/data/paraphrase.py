"""Instruction paraphrase augmentation: a training window's instruction re-drawn from its id's paraphrases.

Why: every instruction id has four paraphrases (lad_drive/resources/instructions.json) and the packer draws one per
clip, so a small data set shows most paraphrases of a rule only a few times and some never — the embedded default's
80 routes (seed 42) hold no "At the next T-junction, go right." at all, and the trained head reads that unseen
sentence in validation as STRAIGHT (docs/results.md §16). LMDrive's data set is large enough that every paraphrase
occurs under every manoeuvre; re-drawing the paraphrase per window and epoch gives a small one the same coverage.
The arguments (``[x]`` / ``[y]`` metres, ``[side]``) are read back from the clip's own text by matching it against
its id's paraphrases, so the shards need no extra field; a text that matches none (a user's own table) is kept.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

import torch

from lad_drive.data.instructions import InstructionTable, eligible_paraphrases, fill_placeholders

_SLOT = re.compile(r"\\\[(x|y|side)\\\]")  # a placeholder as re.escape writes it
_SLOT_PATTERNS = {"x": r"(?P<x>\d+)", "y": r"(?P<y>\d+)", "side": r"(?P<side>left|right)"}


def _pattern(paraphrase: str) -> re.Pattern:
    return re.compile(_SLOT.sub(lambda m: _SLOT_PATTERNS[m.group(1)], re.escape(paraphrase)))


class Paraphraser:
    """``paraphrase(instruction_id, text, generator)``: the same instruction in a uniformly drawn paraphrase."""

    def __init__(self, table: InstructionTable | None = None):
        self.table = table or InstructionTable.load()
        self._patterns = {i: [_pattern(t) for t in e.paraphrases] for i, e in self.table.entries.items()}

    def fills(self, instruction_id: int, text: str) -> dict[str, str] | None:
        """The placeholder values that render ``text`` from one of the id's paraphrases (None: it matches none)."""
        for pattern in self._patterns.get(int(instruction_id), []):
            match = pattern.fullmatch(text)
            if match:
                return match.groupdict()
        return None

    def paraphrase(self, instruction_id: int, text: str, generator: torch.Generator | None = None) -> str:
        fill = self.fills(instruction_id, text)
        if fill is None:
            return text
        eligible = eligible_paraphrases(self.table.entries[int(instruction_id)].paraphrases, fill)
        return fill_placeholders(eligible[int(torch.randint(len(eligible), (), generator=generator))], fill)

    def __call__(self, clip: Mapping[str, Any], generator: torch.Generator | None = None) -> Mapping[str, Any]:
        """The clip with its instruction re-drawn (the clip itself when it has no known instruction id)."""
        instruction_id = int(clip.get("instruction_id", -1))
        if instruction_id < 0 or "instruction" not in clip:
            return clip
        return {**clip, "instruction": self.paraphrase(instruction_id, str(clip["instruction"]), generator)}
