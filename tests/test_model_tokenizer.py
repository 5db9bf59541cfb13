"""The instruction tokenizer: built offline from the paraphrase table, right-padded (C2), JSON inside checkpoints."""

from __future__ import annotations

import json

import pytest
from omegaconf import OmegaConf
from test_model_support import one_torch_thread  # noqa: F401

from lad_drive.data.instructions import InstructionTable
from lad_drive.errors import ConfigError
from lad_drive.models.tokenizer import WordTokenizer, build_tokenizer, tokenizer_from_json_dict


def test_every_instruction_word_is_in_the_vocabulary():
    texts = InstructionTable.load().all_texts()
    tok = build_tokenizer(OmegaConf.create({"kind": "word", "max_length": 64}), OmegaConf.create({"path": None}))
    ids, mask = tok.encode_batch(texts)
    assert not (ids[mask] == tok.unk_id).any()
    assert (ids[:, 0] == tok.bos_id).all()


def test_batches_are_right_padded_with_a_mask():
    tok = WordTokenizer.from_texts(["turn left", "go straight at the junction"], max_length=8)
    ids, mask = tok.encode_batch(["turn left", "go straight at the junction"])
    assert ids.shape == mask.shape == (2, 6)  # [BOS] + 5 words
    assert mask[0].tolist() == [True, True, True, False, False, False]
    assert (ids[0, 3:] == tok.pad_id).all()


def test_unknown_words_and_truncation():
    tok = WordTokenizer.from_texts(["turn left"], max_length=3)
    assert tok.encode("turn right now please") == [tok.bos_id, tok.index["turn"], tok.unk_id]


def test_json_round_trip_reproduces_the_ids():
    tok = WordTokenizer.from_texts(["Take the next left.", "Keep going straight!"], max_length=16)
    restored = tokenizer_from_json_dict(json.loads(json.dumps(tok.to_json_dict())))
    assert restored.vocab == tok.vocab
    assert restored.encode_batch(["take the left"])[0].tolist() == tok.encode_batch(["take the left"])[0].tolist()


def test_llama_tokenizer_needs_the_llm_folder(tmp_path):
    cfg = OmegaConf.create({"kind": "llama", "max_length": 64})
    with pytest.raises(ConfigError, match="model.llm.path"):
        build_tokenizer(cfg, OmegaConf.create({"path": None}))
    with pytest.raises(ConfigError, match="LAD_LLM_PATH"):
        build_tokenizer(cfg, OmegaConf.create({"path": str(tmp_path / "missing")}))


def test_llm_folder_tokenizer_gets_a_pad_token(tmp_path):
    """The folder's tokenizer is used as is, plus [PAD] (LLaMA: 32000 → 32001), and survives the JSON round trip."""
    from tokenizers import Tokenizer
    from tokenizers.models import WordLevel
    from tokenizers.pre_tokenizers import Whitespace
    from transformers import PreTrainedTokenizerFast

    vocab = {"<unk>": 0, "<s>": 1, "</s>": 2, "turn": 3, "left": 4}
    backend = Tokenizer(WordLevel(vocab, unk_token="<unk>"))
    backend.pre_tokenizer = Whitespace()
    PreTrainedTokenizerFast(tokenizer_object=backend, unk_token="<unk>", bos_token="<s>",
                            eos_token="</s>").save_pretrained(tmp_path)
    cfg = OmegaConf.create({"kind": "llama", "max_length": 8})
    tok = build_tokenizer(cfg, OmegaConf.create({"path": str(tmp_path)}))
    assert tok.vocab_size == len(vocab) + 1 and tok.pad_id == len(vocab)
    ids, mask = tok.encode_batch(["turn left", "turn"])
    assert ids[1, mask[1].sum():].eq(tok.pad_id).all()
    assert tokenizer_from_json_dict(tok.to_json_dict()).encode_batch(["turn left"])[0].tolist() == ids[:1].tolist()
