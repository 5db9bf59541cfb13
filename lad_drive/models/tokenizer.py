"""Instruction tokenizers: an offline word-level one for the CPU default, the LLaMA one for the paper config.

Both expose the same small interface (``encode_batch``, ``vocab_size``, ``pad_id``, ``to_json_dict``) so the data
module tokenises instructions without knowing which model it feeds. The word tokenizer is rebuilt from a JSON dict,
so it can travel inside a checkpoint: the closed-loop agent then tokenises exactly as training did.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from pathlib import Path

import torch

from lad_drive.errors import ConfigError

_WORD_PATTERN = re.compile(r"[a-z0-9]+|[^\sa-z0-9]")
SPECIAL_TOKENS = ("[PAD]", "[UNK]", "[BOS]")


def split_words(text: str) -> list[str]:
    """Lower-case words and single punctuation marks: the unit of the word-level vocabulary."""
    return _WORD_PATTERN.findall(text.lower())


class WordTokenizer:
    """Word-level tokenizer whose vocabulary is every word of the instruction paraphrase table.

    Unknown words map to ``[UNK]``; every sequence starts with ``[BOS]`` so an empty instruction still has a token.
    """

    kind = "word"

    def __init__(self, vocab: Sequence[str], max_length: int):
        if list(vocab[: len(SPECIAL_TOKENS)]) != list(SPECIAL_TOKENS):
            raise ConfigError(f"word tokenizer vocabulary must start with {SPECIAL_TOKENS} (model.tokenizer)")
        self.vocab = list(vocab)
        self.index = {word: i for i, word in enumerate(self.vocab)}
        self.max_length = int(max_length)
        self.pad_id, self.unk_id, self.bos_id = 0, 1, 2

    @classmethod
    def from_texts(cls, texts: Iterable[str], max_length: int) -> WordTokenizer:
        words = sorted({w for text in texts for w in split_words(text)})
        return cls(list(SPECIAL_TOKENS) + words, max_length)

    @classmethod
    def from_json_dict(cls, data: dict) -> WordTokenizer:
        return cls(data["vocab"], data["max_length"])

    def to_json_dict(self) -> dict:
        return {"kind": self.kind, "vocab": self.vocab, "max_length": self.max_length}

    @property
    def vocab_size(self) -> int:
        return len(self.vocab)

    def encode(self, text: str) -> list[int]:
        ids = [self.bos_id] + [self.index.get(w, self.unk_id) for w in split_words(text)]
        return ids[: self.max_length]

    def encode_batch(self, texts: Sequence[str]) -> tuple[torch.Tensor, torch.Tensor]:
        """Right-padded ``instruction_ids`` long [B, L] and ``instruction_mask`` bool [B, L] (contract C2)."""
        return _pad([self.encode(t) for t in texts], self.pad_id)


class LlamaInstructionTokenizer:
    """The LLM folder's own tokenizer, whatever its kind: LLaMA's sentencepiece ``tokenizer.model`` (``[PAD]`` added:
    vocabulary 32001, as LMDrive and LAD-Drive) or a ``tokenizer.json`` fast tokenizer such as SmolLM2's byte-level
    BPE (which has a pad token of its own, so its vocabulary stays 49152). Instructions are encoded as the tokenizer
    says (BOS only where it adds one), never through a chat template: LMDrive feeds the bare instruction text."""

    kind = "llama"

    def __init__(self, path: str, max_length: int):
        from transformers import AutoTokenizer

        folder = Path(path)
        if not folder.is_dir():
            raise ConfigError(f"LLM folder {path!r} not found: set model.llm.path or LAD_LLM_PATH")
        self.path = str(folder)
        self.max_length = int(max_length)
        try:
            self.hf = AutoTokenizer.from_pretrained(self.path)
        except (ImportError, ValueError, OSError) as exc:
            hint = "" if (folder / "tokenizer.json").is_file() else (
                ". A LLaMA tokenizer.model without tokenizer.json needs `pip install sentencepiece protobuf`")
            raise ConfigError(f"cannot read the tokenizer in {self.path!r} (model.llm.path): {exc}{hint}") from exc
        if self.hf.pad_token is None or self.hf.pad_token == self.hf.unk_token:
            self.hf.add_special_tokens({"pad_token": "[PAD]"})
        self.pad_id = int(self.hf.pad_token_id)

    @classmethod
    def from_json_dict(cls, data: dict) -> LlamaInstructionTokenizer:
        return cls(data["path"], data["max_length"])

    def to_json_dict(self) -> dict:
        return {"kind": self.kind, "path": self.path, "max_length": self.max_length}

    @property
    def vocab_size(self) -> int:
        return len(self.hf)

    def encode_batch(self, texts: Sequence[str]) -> tuple[torch.Tensor, torch.Tensor]:
        ids = [self.hf(t, truncation=True, max_length=self.max_length)["input_ids"] for t in texts]
        return _pad(ids, self.pad_id)


def _pad(sequences: list[list[int]], pad_id: int) -> tuple[torch.Tensor, torch.Tensor]:
    length = max(1, max(len(s) for s in sequences)) if sequences else 1
    ids = torch.full((len(sequences), length), pad_id, dtype=torch.long)
    mask = torch.zeros((len(sequences), length), dtype=torch.bool)
    for row, seq in enumerate(sequences):
        ids[row, : len(seq)] = torch.tensor(seq, dtype=torch.long)
        mask[row, : len(seq)] = True
    return ids, mask


def tokenizer_from_json_dict(data: dict) -> WordTokenizer | LlamaInstructionTokenizer:
    """Rebuild a tokenizer saved with :meth:`to_json_dict` (e.g. from a checkpoint's hyper-parameters)."""
    kinds = {"word": WordTokenizer, "llama": LlamaInstructionTokenizer}
    if data.get("kind") not in kinds:
        raise ConfigError(f"unknown tokenizer kind {data.get('kind')!r} (expected one of {sorted(kinds)})")
    return kinds[data["kind"]].from_json_dict(data)


def instruction_texts() -> list[str]:
    """Every instruction paraphrase the data can produce: the word tokenizer's vocabulary source."""
    try:
        from lad_drive.data.instructions import InstructionTable
    except ImportError as exc:
        raise ConfigError(
            "lad_drive.data.instructions is unavailable; pass a tokenizer to build_model (model.tokenizer)"
        ) from exc
    return list(InstructionTable.load().all_texts())


def build_tokenizer(tokenizer_cfg, llm_cfg, texts: Iterable[str] | None = None):
    """Tokenizer for ``model.tokenizer.kind``: ``word`` (built offline from ``texts``) or ``llama`` (LLM folder)."""
    kind = tokenizer_cfg.kind
    if kind == "word":
        return WordTokenizer.from_texts(instruction_texts() if texts is None else texts, tokenizer_cfg.max_length)
    if kind == "llama":
        if not llm_cfg.path:
            raise ConfigError("the llama tokenizer needs the LLM folder: set model.llm.path or LAD_LLM_PATH")
        return LlamaInstructionTokenizer(llm_cfg.path, tokenizer_cfg.max_length)
    raise ConfigError(f"model.tokenizer.kind must be 'word' or 'llama', got {kind!r}")
