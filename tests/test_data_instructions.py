"""The instruction table: all 65 LMDrive ids, families from LMDrive's rule registry, placeholders always filled."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lad_drive.data.instructions import InstructionError, InstructionTable
from lad_drive.errors import ConfigError


@pytest.fixture(scope="module")
def table():
    return InstructionTable.load()


def test_all_65_ids_have_several_paraphrases_and_the_documented_family(table):
    families = {**dict.fromkeys(range(0, 34), "Turn"), **dict.fromkeys(range(34, 50), "Follow"),
                **dict.fromkeys(range(50, 60), "Notice"), **dict.fromkeys(range(60, 65), "Other")}
    for i, family in families.items():
        assert table.family(i) == family
        assert len(table.entries[i].paraphrases) >= 3
    assert table.rule(0) == "Turn-01-L" and table.rule(9) == "Turn-02-S-dis" and table.rule(33) == "Turn-06-S-S"
    assert table.rule(34) == "Follow-01-L" and table.rule(57) == "Notice-08-R" and table.rule(64) == "Other-05"


def test_placeholders_are_filled_from_instruction_args(table):
    rng = np.random.default_rng(0)
    for _ in range(10):
        text = table.render(7, [23.6], rng)  # Turn-02-L-dis: "... [x] metres ..."
        assert "24" in text and "[" not in text
    text = table.render(64, [30, -4.2], np.random.default_rng(1))  # go to point: ahead, side (LMDrive: + = right)
    assert "30" in text and "4" in text and "left" in text and "[" not in text
    assert "right" in table.render(64, ["30", "5"], np.random.default_rng(1))  # numeric strings work too


def test_rendering_is_seeded(table):
    a = [table.render(4, [], np.random.default_rng(5)) for _ in range(3)]
    b = [table.render(4, [], np.random.default_rng(5)) for _ in range(3)]
    assert a == b
    assert len({table.render(4, [], np.random.default_rng(s)) for s in range(20)}) > 1


def test_unknown_ids_and_missing_arguments_raise(table):
    with pytest.raises(InstructionError, match="unknown instruction id"):
        table.render(65, [], np.random.default_rng(0))
    with pytest.raises(InstructionError, match="needs arguments"):
        table.render(2, [], np.random.default_rng(0))


def test_a_user_lmdrive_instruction_dict_is_accepted(tmp_path, table):
    user = {str(i): [f"instruction {i} go left/right after [x] metres"] for i in range(65)}
    path = tmp_path / "instruction_dict.json"
    path.write_text(json.dumps(user))
    loaded = InstructionTable.load(path)
    assert loaded.family(5) == "Turn"  # families come from the packaged table
    assert loaded.render(64, [10, 3], np.random.default_rng(0)) == "instruction 64 go right after 10 metres"


def test_incomplete_user_tables_are_a_config_error(tmp_path):
    path = tmp_path / "instruction_dict.json"
    path.write_text(json.dumps({"0": ["turn left"]}))
    with pytest.raises(ConfigError, match="no paraphrases"):
        InstructionTable.load(path)
    with pytest.raises(ConfigError, match="does not exist"):
        InstructionTable.load(tmp_path / "missing.json")


def test_all_texts_is_the_tokenizer_vocabulary_source(table):
    texts = table.all_texts()
    assert len(texts) == sum(len(e.paraphrases) for e in table.entries.values())
    assert any("[x]" in t for t in texts)
