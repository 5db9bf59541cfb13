"""Instruction paraphrases keyed by LMDrive instruction id (0-64), with placeholders filled from the arguments.

LMDrive's loader forgets to fill ``[x]``/``[y]``/``left/right`` during training (the text then differs from
evaluation); this table always fills them. The packaged table is the project's own wording; a user's LMDrive
``instruction_dict.json`` (``{"0": [text, ...], ...}``) is accepted too and keeps the packaged rule/family names.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from lad_drive.errors import ConfigError

NUM_INSTRUCTIONS = 65
PLACEHOLDER = re.compile(r"\[(x|y|side)\]")
# LMDrive's own dictionary writes the side word literally; it becomes our [side] placeholder.
_LMDRIVE_SIDE_TOKEN = "left/right"


class InstructionError(ValueError):
    """An instruction cannot be rendered (unknown id, missing arguments); the packer counts it as a skip."""


@dataclass(frozen=True)
class InstructionEntry:
    rule: str
    family: str
    paraphrases: tuple[str, ...]


def _packaged_table_path() -> Path:
    return Path(str(resources.files("lad_drive") / "resources" / "instructions.json"))


def _numeric_args(args) -> list[float]:
    """LMDrive stores arguments as numbers or numeric strings; anything else carries no distance."""
    values = []
    for a in args or []:
        try:
            values.append(float(a))
        except (TypeError, ValueError):
            continue
    return values


def _format_metres(value: float) -> str:
    return str(int(round(abs(value))))


def eligible_paraphrases(paraphrases, fill: dict[str, str]) -> list[str]:
    """The paraphrases whose placeholders ``fill`` (``{"x", "y", "side"}`` values) can all fill."""
    return [t for t in paraphrases if set(PLACEHOLDER.findall(t)) <= set(fill)]


def fill_placeholders(paraphrase: str, fill: dict[str, str]) -> str:
    """``paraphrase`` with its ``[x]`` / ``[y]`` / ``[side]`` replaced by ``fill``'s values."""
    return PLACEHOLDER.sub(lambda m: fill[m.group(1)], paraphrase)


class InstructionTable:
    """id -> rule, family and paraphrases; ``render`` picks a paraphrase with the caller's RNG and fills it."""

    def __init__(self, entries: dict[int, InstructionEntry], side_positive: str = "right", source: str = ""):
        missing = sorted(set(range(NUM_INSTRUCTIONS)) - set(entries))
        if missing:
            raise ConfigError(f"instruction table {source or '<memory>'}: ids {missing} have no paraphrases")
        if side_positive not in ("left", "right"):
            raise ConfigError(f"instruction table {source}: side_positive must be 'left' or 'right'")
        self.entries = entries
        self.side_positive = side_positive
        self.source = source

    # --- loading ------------------------------------------------------------------------------------------

    @classmethod
    def load(cls, path: str | Path | None = None) -> InstructionTable:
        """Load the packaged table (``path=None``), a table in this project's format, or an LMDrive dict."""
        packaged = cls._read_project_format(_packaged_table_path())
        if path is None:
            return packaged
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError as exc:
            raise ConfigError(f"instruction table {path} does not exist") from exc
        except (OSError, json.JSONDecodeError) as exc:
            raise ConfigError(f"instruction table {path} is not readable JSON: {exc}") from exc
        if isinstance(data, dict) and "instructions" in data:
            return cls._from_project_dict(data, str(path))
        if isinstance(data, dict):
            return cls._from_lmdrive_dict(data, packaged, str(path))
        raise ConfigError(f"instruction table {path}: expected a JSON object")

    @classmethod
    def _read_project_format(cls, path: Path) -> InstructionTable:
        return cls._from_project_dict(json.loads(path.read_text()), str(path))

    @classmethod
    def _from_project_dict(cls, data: dict, source: str) -> InstructionTable:
        entries = {}
        for key, value in data["instructions"].items():
            texts = tuple(str(t) for t in value.get("paraphrases", []))
            if not texts:
                raise ConfigError(f"instruction table {source}: id {key} has no paraphrases")
            entries[int(key)] = InstructionEntry(str(value["rule"]), str(value["family"]), texts)
        return cls(entries, data.get("side_positive", "right"), source)

    @classmethod
    def _from_lmdrive_dict(cls, data: dict, packaged: InstructionTable, source: str) -> InstructionTable:
        entries = {}
        for key, texts in data.items():
            try:
                idx = int(key)
            except ValueError as exc:
                raise ConfigError(f"instruction table {source}: key {key!r} is not an instruction id") from exc
            if idx not in packaged.entries:
                raise ConfigError(f"instruction table {source}: id {idx} is outside 0..{NUM_INSTRUCTIONS - 1}")
            if isinstance(texts, str):
                texts = [texts]
            converted = tuple(str(t).replace(_LMDRIVE_SIDE_TOKEN, "[side]") for t in texts)
            if not converted:
                raise ConfigError(f"instruction table {source}: id {idx} has no paraphrases")
            base = packaged.entries[idx]
            entries[idx] = InstructionEntry(base.rule, base.family, converted)
        return cls(entries, packaged.side_positive, source)

    # --- queries ------------------------------------------------------------------------------------------

    def _entry(self, instruction_id: int) -> InstructionEntry:
        try:
            return self.entries[int(instruction_id)]
        except (KeyError, TypeError, ValueError) as exc:
            raise InstructionError(f"unknown instruction id {instruction_id!r}") from exc

    def family(self, instruction_id: int) -> str:
        return self._entry(instruction_id).family

    def rule(self, instruction_id: int) -> str:
        return self._entry(instruction_id).rule

    def all_texts(self) -> list[str]:
        """Every paraphrase with its placeholders (the tokenizer vocabulary is built from these plus digits)."""
        return [t for i in sorted(self.entries) for t in self.entries[i].paraphrases]

    def render(self, instruction_id: int, args, rng: np.random.Generator) -> str:
        """A paraphrase of ``instruction_id`` with ``[x]``, ``[y]`` and ``[side]`` filled from ``args``.

        Paraphrases whose placeholders cannot be filled from ``args`` are not eligible; if none is, the
        instruction cannot be rendered (``InstructionError``).
        """
        entry = self._entry(instruction_id)
        values = _numeric_args(args)
        fill = {}
        if values:
            fill["x"] = _format_metres(values[0])
        if len(values) >= 2:
            fill["y"] = _format_metres(values[1])
            positive_is_right = self.side_positive == "right"
            fill["side"] = "right" if (values[1] >= 0) == positive_is_right else "left"
        eligible = eligible_paraphrases(entry.paraphrases, fill)
        if not eligible:
            raise InstructionError(
                f"instruction {instruction_id} ({entry.rule}) needs arguments {sorted(set(PLACEHOLDER.findall(entry.paraphrases[0])))}, got {list(args or [])}"
            )
        return fill_placeholders(eligible[int(rng.integers(len(eligible)))], fill)
